"""The Segment Anything backend runs end to end with a small, randomly initialised SAM.

No weights can be downloaded here, so the masks are meaningless; what is checked is the code
path: pseudo-RGB -> SAM's automatic mask generator -> masks cut to the table model's
foreground -> a well-formed instance image that covers every foreground pixel and no table.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from _scene_synth import make_cube, rect  # noqa: E402


def _tiny_sam():
    torch = pytest.importorskip("torch")
    sa = pytest.importorskip("segment_anything")
    from segment_anything.modeling import ImageEncoderViT, MaskDecoder, PromptEncoder, Sam, TwoWayTransformer

    torch.manual_seed(0)
    img, patch, dim = 128, 16, 256
    emb = img // patch
    sam = Sam(
        image_encoder=ImageEncoderViT(
            img_size=img, patch_size=patch, embed_dim=32, depth=1, num_heads=2, out_chans=dim, global_attn_indexes=(0,)
        ),
        prompt_encoder=PromptEncoder(
            embed_dim=dim, image_embedding_size=(emb, emb), input_image_size=(img, img), mask_in_chans=8
        ),
        mask_decoder=MaskDecoder(
            num_multimask_outputs=3,
            transformer=TwoWayTransformer(depth=1, embedding_dim=dim, mlp_dim=64, num_heads=2),
            transformer_dim=dim,
            iou_head_depth=1,
            iou_head_hidden_dim=16,
        ),
    )
    assert sa.sam_model_registry  # the registry the CLI uses for real checkpoints exists
    return sam.eval()


def test_sam_backend_runs_with_random_weights():
    import torch

    torch.set_num_threads(1)
    from spectralgrasp.perception.segment import SamSegmenter

    shape = (90, 110)
    a, b = rect(shape, 10, 50, 10, 50), rect(shape, 50, 85, 60, 105)
    cube, inst = make_cube(shape, [(a, "wool/blue"), (b, "acetate/yellow")])
    seg = SamSegmenter(_tiny_sam(), points_per_side=4, pred_iou_thresh=0.0, stability_score_thresh=0.0).segment(cube)
    assert seg.labels.shape == shape and seg.labels.dtype == np.int32
    assert seg.info["backend"] == "sam" and seg.info["sam_proposals"] >= 0
    assert seg.labels.max() >= 2  # at least the two pieces (SAM's masks or, failing those, connectivity)
    assert seg.foreground[a].mean() > 0.9 and seg.foreground[b].mean() > 0.9
    assert seg.foreground[inst < 0].mean() < 0.05
    assert np.array_equal(np.unique(seg.labels), np.arange(seg.labels.max() + 1))
