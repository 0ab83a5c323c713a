"""Scale-out on engines people already run: Ray for datasets and batch perception, torchrun for training.

  ray_runtime.py   connecting to a Ray cluster (`--ray ADDRESS|auto`), and a throw-away loopback
                   head (`LocalRayHead`) for tests and benchmarks
  datasets.py      `dataset make --ray`: one Ray task per scene, each writing its own scene folder
                   into the build folder; the manifest is assembled by the driver at the end
  perception.py    `classify-batch`: every cube of a folder classified, in-process or one Ray task
                   per cube
  ddp.py           what `spectralgrasp train` needs to run under torchrun (DDP, gloo / nccl)

Nothing here changes what is computed: a scene or a probabilities file made by a Ray task is
byte-for-byte the one the in-process run writes (tests/test_cluster_ray.py), and a model trained
on N processes takes the one-process optimiser steps on the same pixels, up to BatchNorm's
per-rank batch statistics (tests/test_cluster_train_ddp.py).
Ray and torch are imported inside the functions, so importing this package costs nothing.
See docs/cluster.md.
"""
