"""A trained model on disk: everything needed to classify a cube, checked before it is used.

  MODEL_DIR/config.json   format, model name, input kind, patch size, n_bands, n_features, labels,
                          training configuration, data and split, figures
  MODEL_DIR/labels.json   class names, index = output channel
  MODEL_DIR/mnf.npz       the MNF transform fitted on the training pixels (perception/mnf.py),
                          with the wavelength grid it was fitted on
  MODEL_DIR/weights.pt    torch state_dict
  MODEL_DIR/weights.npz   optional: the same state_dict as numpy arrays, for the runtimes that do not
                          import torch (the compiled `ours` kernel, `models/ours_kernel.py`)
  MODEL_DIR/model.onnx    the same network, MNF features -> probabilities (softmax included),
                          batch dimension dynamic; for spectrum models it is run with the MNF put in
                          front of it at load time (`with_mnf`: spectra -> probabilities, one graph)
  MODEL_DIR/README.md     the model card: data, split, figures, how it was made
  MODEL_DIR/objects.npz   optional: the object-level discriminant on a piece's mean MNF features or mean
                          reflectance (perception/object_model.py); config.json's "object_model"
                          says it is there

The folder is written beside its destination and renamed into place, so a reader sees the old
model or the complete new one. `ModelDir.load` refuses a folder with a missing file or files that
disagree (other band count, other wavelength grid, other label set, other feature count), naming
the field.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from spectralgrasp.errors import FieldError
from spectralgrasp.perception.mnf import MNFTransform

FORMAT_NAME = "spectralgrasp.model_dir"
FORMAT_VERSION = 1
FILES = ("config.json", "labels.json", "mnf.npz", "weights.pt", "model.onnx", "README.md")
# The files whose SHA-256 config.json records ("sha256") and ModelDir.load checks: a truncated or
# swapped weights file is named as such instead of failing deep in torch or ONNX Runtime.
HASHED = ("labels.json", "mnf.npz", "weights.pt", "weights.npz", "model.onnx", "objects.npz")
OPTIONAL = ("weights.npz",)


def file_hashes(folder: Path, names: Sequence[str] = HASHED) -> dict[str, str]:
    """SHA-256 of each of `names` that `folder` holds."""
    return {f: hashlib.sha256((folder / f).read_bytes()).hexdigest() for f in names if (folder / f).is_file()}


def record_hashes(folder: Path) -> None:
    """Write the current files' hashes into `folder`/config.json (after any of them changed)."""
    from spectralgrasp.util_io import write_json

    cfg = json.loads((folder / "config.json").read_text())
    cfg["sha256"] = file_hashes(folder)
    write_json(folder / "config.json", cfg)


def check_hashes(folder: Path, cfg: dict[str, Any]) -> None:
    """Refuse a model dir whose files differ from the hashes its config.json records (none: not checked,
    a model dir written before they were recorded)."""
    recorded = cfg.get("sha256")
    if recorded is None:
        return
    found = file_hashes(folder, tuple(recorded))
    for name, want in sorted(recorded.items()):
        f = folder / name
        if name not in found and name in OPTIONAL:
            continue  # weights.npz may be left out: the numba runtime is then not offered
        if name not in found:
            raise FieldError(str(f), "(file)", "missing (config.json records its hash)", "copy the complete model dir")
        got = found[name]
        if got != want:
            raise FieldError(
                str(f),
                "sha256",
                f"{got[:12]}... differs from config.json's {want[:12]}... (the file is damaged, cut short, or "
                "from another model)",
                "copy the model dir again, or retrain",
            )


# The shipped textile models (fibre labels, the paper's four fibres), one per simulated sensor:
# the full PRISM sensor (871 x 512 x 448 cubes) and the quick one (`--quick`, 24 bands). How each
# was made is in its README.md and in docs/perception-classifiers.md.
DEFAULT_MODEL_DIR = Path(__file__).parent / "default_model"
DEFAULT_QUICK_MODEL_DIR = Path(__file__).parent / "default_model_quick"


def default_model_dir(n_bands: int | None = None) -> Path:
    """The shipped model for cubes of `n_bands` bands (the full sensor's when None)."""
    if n_bands is None:
        return DEFAULT_MODEL_DIR
    for d in (DEFAULT_MODEL_DIR, DEFAULT_QUICK_MODEL_DIR):
        try:
            if json.loads((d / "config.json").read_text()).get("n_bands") == n_bands:
                return d
        except (OSError, json.JSONDecodeError):
            continue
    raise FieldError(
        "default model",
        "n_bands",
        f"no shipped model for {n_bands}-band cubes (the shipped ones are for the simulated full and quick sensors)",
        "train one: `spectralgrasp train --data ... -o DIR`",
    )


ONNX_OPSET = 17


def export_onnx(model, path: Path, input_shape: tuple[int, ...]) -> None:
    """Export `model` (logits) with a softmax, dynamic batch, to `path`."""
    import torch

    class WithSoftmax(torch.nn.Module):
        def __init__(self, m):
            super().__init__()
            self.m = m

        def forward(self, x):
            return torch.softmax(self.m(x), dim=1)

    import warnings

    net = WithSoftmax(model).eval()
    dummy = torch.zeros((2,) + tuple(input_shape))
    with warnings.catch_warnings():
        # the TorchScript exporter is deprecated in favour of torch.export; it needs no onnxscript
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            net,
            (dummy,),
            str(path),
            input_names=["features"],
            output_names=["probabilities"],
            dynamic_axes={"features": {0: "n"}, "probabilities": {0: "n"}},
            opset_version=ONNX_OPSET,
            dynamo=False,
        )


def with_mnf(model, mnf: MNFTransform):
    """The spectrum network `model` (an onnx.ModelProto, input (n, k) MNF features) with the MNF in
    front: input "spectra" (n, B), outputs "probabilities" (n, C) and the MNF "features" (n, k).

    Why one graph: ONNX Runtime's GEMM projects the 448-band spectra about twice as fast as
    numpy's BLAS on this machine, and a block's features then stay in cache for the network instead
    of going through memory and a Python call (`spectralgrasp bench --only classifier_throughput`).
    The same arithmetic as `MNFTransform.apply` followed by the network: float32 spectra @
    matrix + offset."""
    import onnx
    from onnx import helper, numpy_helper

    fused = onnx.ModelProto()
    fused.CopyFrom(model)
    g = fused.graph
    (old,) = [i for i in g.input if i.name not in {t.name for t in g.initializer}]
    feat = old.name
    g.initializer.extend(
        [
            numpy_helper.from_array(mnf.matrix.astype(np.float32), "mnf_matrix"),
            numpy_helper.from_array(mnf.offset.astype(np.float32), "mnf_offset"),
        ]
    )
    nodes = [
        helper.make_node("MatMul", ["spectra", "mnf_matrix"], ["mnf_projected"]),
        helper.make_node("Add", ["mnf_projected", "mnf_offset"], [feat]),
    ]
    for n in reversed(nodes):
        g.node.insert(0, n)
    g.input.remove(old)
    g.input.insert(0, helper.make_tensor_value_info("spectra", onnx.TensorProto.FLOAT, ["n", mnf.n_bands]))
    g.output.append(helper.make_tensor_value_info(feat, onnx.TensorProto.FLOAT, ["n", mnf.n_components]))
    onnx.checker.check_model(fused)
    return fused


def write_weights_npz(state: dict, path: Path) -> None:
    """A torch state_dict as an .npz of numpy arrays (same keys), written to a temporary name first."""
    from spectralgrasp.util_io import atomic_path

    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **{k: v.detach().cpu().numpy() for k, v in state.items()})


def mnf_graph(mnf: MNFTransform):
    """The MNF alone as an ONNX graph: "spectra" (n, B) -> "features" (n, k), float32."""
    import onnx
    from onnx import helper, numpy_helper

    g = helper.make_graph(
        [
            helper.make_node("MatMul", ["spectra", "mnf_matrix"], ["mnf_projected"]),
            helper.make_node("Add", ["mnf_projected", "mnf_offset"], ["features"]),
        ],
        "mnf",
        [helper.make_tensor_value_info("spectra", onnx.TensorProto.FLOAT, ["n", mnf.n_bands])],
        [helper.make_tensor_value_info("features", onnx.TensorProto.FLOAT, ["n", mnf.n_components])],
        [
            numpy_helper.from_array(mnf.matrix.astype(np.float32), "mnf_matrix"),
            numpy_helper.from_array(mnf.offset.astype(np.float32), "mnf_offset"),
        ],
    )
    return helper.make_model(g, opset_imports=[helper.make_opsetid("", ONNX_OPSET)])


def object_model_config(object_model, **extra) -> dict[str, Any]:
    """config.json's "object_model" entry: what kind it is and what it was fitted on."""
    kind = (
        "linear discriminant on the mean MNF features of a piece"
        if object_model.input == "mnf"
        else "linear discriminants on the log mean reflectance of a piece: a gate over dyes, one over "
        "fibres per dye (perception/object_model.py)"
    )
    return {"kind": kind, "input": object_model.input, "n_train_objects": object_model.n_train_objects, **extra}


def write_model_dir(
    path: str | os.PathLike,
    *,
    config: dict[str, Any],
    labels: tuple[str, ...],
    mnf: MNFTransform,
    model,
    card: str,
    object_model=None,
) -> Path:
    """Write a complete model dir atomically (see module docstring). Only rank 0 of a
    distributed run should call this."""
    import torch

    from spectralgrasp.util_io import write_json

    out = Path(path)
    if out.exists() and any(out.iterdir()) and not (out / "config.json").exists():
        raise FieldError(str(out), "(path)", "exists, is not empty and is not a model dir", "choose another -o")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o777 & ~mask)
        cfg = dict(
            config,
            format=FORMAT_NAME,
            format_version=FORMAT_VERSION,
            labels=list(labels),
            n_bands=mnf.n_bands,
            n_features=mnf.n_components,
        )
        if object_model is not None:
            cfg["object_model"] = object_model_config(object_model)
            np.savez(tmp / "objects.npz", **object_model.to_arrays())
        write_json(tmp / "config.json", cfg)
        write_json(tmp / "labels.json", list(labels))
        np.savez(tmp / "mnf.npz", **mnf.to_arrays())
        from spectralgrasp.perception.models import get_spec

        model = model.eval()
        torch.save(model.state_dict(), tmp / "weights.pt")
        write_weights_npz(model.state_dict(), tmp / "weights.npz")
        shape = (
            (mnf.n_components,) if cfg["input"] == "spectrum" else (mnf.n_components, cfg["patch_px"], cfg["patch_px"])
        )
        export_onnx(get_spec(cfg["model"]).for_inference(model, mnf.n_components), tmp / "model.onnx", shape)
        (tmp / "README.md").write_text(card)
        record_hashes(tmp)
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
            os.replace(out, old / "old")
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _npz(path: Path):
    """np.load of a model dir's .npz, or a FieldError naming the file when it is not a readable archive."""
    try:
        return np.load(path, allow_pickle=False)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as e:
        raise FieldError(
            str(path), "(file)", f"not a readable .npz ({e})", "copy the model dir again, or retrain"
        ) from e


@dataclass(frozen=True)
class ModelDir:
    path: Path
    config: dict[str, Any]
    labels: tuple[str, ...]
    mnf: MNFTransform
    object_model: Any = None  # perception.object_model: ObjectSpectrumModel or DyeGatedObjectModel, or None

    @classmethod
    def load(cls, path: str | os.PathLike) -> "ModelDir":
        p = Path(path)
        if not p.is_dir():
            raise FieldError(
                str(p), "(path)", "is not a folder", "point --model to a folder made by `spectralgrasp train`"
            )
        for f in FILES:
            if not (p / f).is_file():
                raise FieldError(str(p), f, "file missing", "retrain or copy the complete model dir")
        try:
            cfg = json.loads((p / "config.json").read_text())
            labels = tuple(json.loads((p / "labels.json").read_text()))
        except json.JSONDecodeError as e:
            raise FieldError(str(p), "config.json/labels.json", f"not valid JSON ({e})") from e
        if cfg.get("format") != FORMAT_NAME:
            raise FieldError(str(p / "config.json"), "format", f"expected {FORMAT_NAME!r}, got {cfg.get('format')!r}")
        check_hashes(p, cfg)
        for k in ("model", "input", "labels", "n_bands", "n_features"):
            if k not in cfg:
                raise FieldError(str(p / "config.json"), k, "missing", "retrain the model")
        if tuple(cfg["labels"]) != labels:
            raise FieldError(
                str(p / "labels.json"), "labels", f"{list(labels)} differ from config.json's {cfg['labels']}"
            )
        with _npz(p / "mnf.npz") as z:
            mnf = MNFTransform.from_arrays(z, str(p / "mnf.npz"))
        if mnf.n_bands != cfg["n_bands"]:
            raise FieldError(
                str(p / "mnf.npz"),
                "n_bands",
                f"MNF fitted on {mnf.n_bands} bands, config says {cfg['n_bands']}",
                "the files come from different models: retrain",
            )
        if mnf.n_components != cfg["n_features"]:
            raise FieldError(
                str(p / "mnf.npz"),
                "n_features",
                f"MNF keeps {mnf.n_components} components, config says {cfg['n_features']}",
                "the files come from different models: retrain",
            )
        if "wavelength_nm" in cfg:
            wl = np.asarray(cfg["wavelength_nm"], np.float64)
            if wl.shape != mnf.wavelength_nm.shape or not np.allclose(wl, mnf.wavelength_nm, atol=1e-6):
                raise FieldError(
                    str(p / "mnf.npz"),
                    "wavelength_nm",
                    "the MNF's wavelength grid differs from config.json's",
                    "the files come from different models: retrain",
                )
        obj = None
        if "object_model" in cfg:
            from spectralgrasp.perception.object_model import load_object_model

            if not (p / "objects.npz").is_file():
                raise FieldError(
                    str(p),
                    "objects.npz",
                    "file missing (config.json names an object model)",
                    "retrain or copy the complete model dir",
                )
            with _npz(p / "objects.npz") as z:
                obj = load_object_model(z, str(p / "objects.npz"))
            want = mnf.n_components if obj.input == "mnf" else mnf.n_bands
            if obj.labels != labels or obj.n_features != want:
                raise FieldError(
                    str(p / "objects.npz"),
                    "labels/n_features",
                    f"the object model has labels "
                    f"{list(obj.labels)} and {obj.n_features} inputs ({obj.input}), the model dir "
                    f"{list(labels)} and {want}",
                    "the files come from different models: retrain",
                )
        return cls(p, cfg, labels, mnf, obj)

    # --- the network ------------------------------------------------------------------------

    def input_shape(self) -> tuple[int, ...]:
        k = self.mnf.n_components
        return (k,) if self.config["input"] == "spectrum" else (k, self.config["patch_px"], self.config["patch_px"])

    def torch_model(self):
        import torch

        from spectralgrasp.perception.models import build_model

        model = build_model(self.config["model"], self.mnf.n_components, len(self.labels))
        try:
            state = torch.load(self.path / "weights.pt", map_location="cpu", weights_only=True)
            model.load_state_dict(state)
        except (RuntimeError, KeyError, EOFError) as e:
            raise FieldError(
                str(self.path / "weights.pt"),
                "weights",
                f"do not fit model {self.config['model']!r} "
                f"with {self.mnf.n_components} features and {len(self.labels)} classes ({e})",
                "retrain the model",
            ) from e
        return model.eval()

    def torch_runner(self, threads: int | None = None) -> Callable[[np.ndarray], np.ndarray]:
        import torch

        if threads:
            torch.set_num_threads(threads)
        from spectralgrasp.perception.models import get_spec

        model = get_spec(self.config["model"]).for_inference(self.torch_model(), self.mnf.n_components)

        def run(x: np.ndarray) -> np.ndarray:
            with torch.inference_mode():
                return torch.softmax(model(torch.from_numpy(np.ascontiguousarray(x, np.float32))), dim=1).numpy()

        return run

    def _onnx_session(self, threads: int | None, mnf_in_front: bool = False):
        import onnx
        import onnxruntime as ort

        opts = ort.SessionOptions()
        if threads:
            opts.intra_op_num_threads = threads
            opts.inter_op_num_threads = 1
        try:
            model = onnx.load(str(self.path / "model.onnx"))
            if mnf_in_front:
                model = with_mnf(model, self.mnf)
            return ort.InferenceSession(model.SerializeToString(), opts, providers=["CPUExecutionProvider"])
        except Exception as e:  # onnx and onnxruntime raise their own unrelated types for bad files
            raise FieldError(
                str(self.path / "model.onnx"), "model.onnx", f"not a loadable ONNX model ({e})", "retrain the model"
            ) from e

    def onnx_spectra_runner(self, threads: int | None = 1) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """Spectrum models only: spectra (n, B) -> (probabilities (n, C), MNF features (n, k)), the
        MNF and the network in one ONNX Runtime graph (`with_mnf`). One session may be run from
        several threads at once (ONNX Runtime allows it); with `threads=1` each call runs on its
        caller's thread, which is how `Classifier` spreads row blocks over the cores."""
        if self.config["input"] != "spectrum":
            raise FieldError(
                str(self.path),
                "input",
                f"{self.config['input']!r} model: the MNF cannot go in front of a patch network",
                "use onnx_runner on MNF features",
            )
        self._check_input(self._onnx_session(threads))  # the network as saved: loadable, input size
        sess = self._onnx_session(threads, mnf_in_front=True)

        def run(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            p, f = sess.run(None, {"spectra": np.ascontiguousarray(x, np.float32)})
            return p, f

        return run

    def numpy_state(self) -> dict[str, np.ndarray] | None:
        """weights.npz as a dict (the state_dict without torch), or None when the dir has none."""
        path = self.path / "weights.npz"
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError) as e:
            raise FieldError(
                str(path), "weights.npz", f"not a readable .npz ({e})", "retrain or delete the file"
            ) from e

    def kernel_spectra_runner(self) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None:
        """`ours` only: spectra (n, B) -> (probabilities, features) through the MNF in ONNX Runtime
        (one thread) and the compiled network (`models/ours_kernel.py`); None where that does not
        apply (another model, no weights.npz, a shape the kernel does not compile)."""
        if self.config["model"] != "ours" or self.config["input"] != "spectrum":
            return None
        state = self.numpy_state()
        from spectralgrasp.perception.models.ours_kernel import OursKernel

        if state is None or not OursKernel.supports(state, self.mnf.n_components):
            return None
        if state["head.weight"].shape[0] != len(self.labels):
            raise FieldError(
                str(self.path / "weights.npz"),
                "head.weight",
                f"{state['head.weight'].shape[0]} outputs, the model dir has {len(self.labels)} labels",
                "the files come from different models: retrain",
            )
        import onnxruntime as ort

        kernel = OursKernel.from_state(state, self.mnf.n_components)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = opts.inter_op_num_threads = 1
        sess = ort.InferenceSession(mnf_graph(self.mnf).SerializeToString(), opts, providers=["CPUExecutionProvider"])

        def run(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            f = sess.run(None, {"spectra": np.ascontiguousarray(x, np.float32)})[0]
            return kernel(f), f

        return run

    def onnx_runner(self, threads: int | None = None) -> Callable[[np.ndarray], np.ndarray]:
        sess = self._onnx_session(threads)
        name = self._check_input(sess)

        def run(x: np.ndarray) -> np.ndarray:
            return sess.run(None, {name: np.ascontiguousarray(x, np.float32)})[0]

        return run

    def _check_input(self, sess) -> str:
        inp = sess.get_inputs()[0]
        want = tuple(self.input_shape())
        got = tuple(inp.shape[1:])
        if got != want:
            raise FieldError(
                str(self.path / "model.onnx"),
                "n_features",
                f"ONNX input {got} differs from MNF + config's {want}",
                "the files come from different models: retrain",
            )
        return inp.name


__all__ = [
    "ModelDir",
    "write_model_dir",
    "export_onnx",
    "with_mnf",
    "mnf_graph",
    "write_weights_npz",
    "DEFAULT_MODEL_DIR",
    "DEFAULT_QUICK_MODEL_DIR",
    "default_model_dir",
    "FILES",
]
