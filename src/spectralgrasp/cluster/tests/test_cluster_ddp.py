"""cluster.ddp: the one-process context is a no-op; under torchrun (2 gloo processes on this
machine) gradients are averaged so the replicas stay identical, each rank gets its own half of
the data, and only rank 0 writes."""

from __future__ import annotations

import json
import textwrap

import pytest

from spectralgrasp.cluster import ddp
from spectralgrasp.cluster.tests._torchrun import run_torchrun

SCRIPT = textwrap.dedent("""
    import json, os, sys
    import torch
    from spectralgrasp.cluster import ddp

    torch.set_num_threads(1)
    out = sys.argv[1]
    ctx = ddp.init_distributed(device="cpu")
    torch.manual_seed(0)
    model = ddp.wrap_model(torch.nn.Linear(3, 1), ctx)
    data = torch.utils.data.TensorDataset(torch.arange(40, dtype=torch.float32).reshape(20, 2).repeat(1, 2)[:, :3],
                                          torch.arange(20, dtype=torch.float32)[:, None])
    sampler = ddp.shard_sampler(data, ctx, seed=1)
    loader = torch.utils.data.DataLoader(data, batch_size=4, sampler=sampler)
    opt = torch.optim.SGD(model.parameters(), lr=1e-4)
    seen = []
    for epoch in range(2):
        ddp.set_epoch(sampler, epoch)
        for x, y in loader:
            seen += y[:, 0].int().tolist()
            opt.zero_grad()
            torch.nn.functional.mse_loss(model(x), y).backward()
            opt.step()
    w = torch.cat([p.detach().flatten() for p in ddp.unwrap(model).parameters()])
    gathered = [torch.zeros_like(w) for _ in range(ctx.world_size)]
    torch.distributed.all_gather(gathered, w)
    mean = ddp.all_reduce_mean(float(ctx.rank), ctx, weight=1.0)
    json.dump({"rank": ctx.rank, "world": ctx.world_size, "backend": ctx.backend, "seen": seen,
               "replicas_equal": all(torch.equal(g, gathered[0]) for g in gathered), "mean_rank": mean},
              open(os.path.join(out, f"rank{ctx.rank}.json"), "w"))
    if ctx.is_writer:
        open(os.path.join(out, "written_by_rank0"), "w").close()
    ddp.shutdown(ctx)
""")


def test_without_torchrun_every_helper_is_a_no_op(monkeypatch):
    for k in ("RANK", "WORLD_SIZE", "LOCAL_RANK"):
        monkeypatch.delenv(k, raising=False)
    ctx = ddp.init_distributed()
    assert not ctx.distributed and ctx.is_writer and ctx.world_size == 1
    model = object()
    assert ddp.wrap_model(model, ctx) is model and ddp.unwrap(model) is model
    assert ddp.shard_sampler([1, 2, 3], ctx) is None
    assert ddp.all_reduce_mean(2.5, ctx) == 2.5
    ddp.barrier(ctx)
    ddp.shutdown(ctx)


def test_two_ranks_together_take_exactly_the_one_process_batch():
    """What `perception.train.fit` relies on when it gives each of N ranks batch_size / N."""
    import numpy as np

    from spectralgrasp.perception.train import BalancedSampler

    y = np.repeat(np.arange(4), [50, 30, 20, 10])
    one = BalancedSampler(y, 64, 5, seed=3).epoch(2)
    ranks = [BalancedSampler(y, 32, 5, seed=3, rank=r, world_size=2).epoch(2) for r in (0, 1)]
    assert len(one) == len(ranks[0]) == len(ranks[1]) == 5  # the same number of optimiser steps
    for step in range(5):
        np.testing.assert_array_equal(np.sort(np.concatenate([ranks[0][step], ranks[1][step]])), np.sort(one[step]))


@pytest.mark.slow
def test_two_gloo_processes_keep_identical_replicas_and_split_the_data(tmp_path):
    script = tmp_path / "train_toy.py"
    script.write_text(SCRIPT)
    outputs = [tmp_path / "rank0.json", tmp_path / "rank1.json", tmp_path / "written_by_rank0"]
    r = run_torchrun([str(script), str(tmp_path)], outputs, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    ranks = [json.loads((tmp_path / f"rank{i}.json").read_text()) for i in (0, 1)]
    assert all(x["world"] == 2 and x["backend"] == "gloo" and x["replicas_equal"] for x in ranks)
    assert all(x["mean_rank"] == 0.5 for x in ranks)
    # per epoch, the two ranks see disjoint halves that together are the whole dataset
    for epoch in range(2):
        halves = [set(x["seen"][epoch * 10 : (epoch + 1) * 10]) for x in ranks]
        assert not halves[0] & halves[1] and halves[0] | halves[1] == set(range(20))
    assert ranks[0]["seen"][:10] != ranks[0]["seen"][10:]  # set_epoch reshuffles
    assert (tmp_path / "written_by_rank0").exists()
