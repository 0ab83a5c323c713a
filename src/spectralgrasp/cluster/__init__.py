"""Scale-out on engines people already run: Ray for datasets and batch perception, torchrun for training.

  ray_runtime.py   connecting to a Ray cluster (`--ray ADDRESS|auto`), and a throw-away loopback
                   head (`LocalRayHead`) for tests and benchmarks
  datasets.py      `dataset make --ray`: one Ray task per scene, each writing its own scene folder
                   into the build folder; the manifest is assembled by the driver at the end

Nothing here changes what is computed: a scene made by a Ray task is byte-for-byte the scene the
in-process `datasets.make.make_dataset` writes for the same seed (tests/test_ray_dataset.py).
Ray is imported inside the functions, so importing this package costs nothing.
"""
