"""RS-Net: RGB terrain patches to 1550-band spectral signatures, terrain classes, friction
and an out-of-distribution score; terrain cost maps and a Smooth-MPPI planner.

The work is done by the ``rsnet`` Rust crate (CPU kernels and WGSL on wgpu); this package
is its Python face, numpy in and out:

>>> import numpy as np, rsnet
>>> engine = rsnet.Engine()                       # bundled trained weights
>>> out = engine.infer(np.zeros((64, 64, 3), np.uint8))
>>> out["spectrum"].shape, out["terrain"][0], float(out["friction"][0])

``rsnet.Planner`` plans over cost maps. Bad input raises ``ValueError``,
GPU failures ``rsnet.GpuError``.
"""

from ._rsnet import Engine, GpuError, Planner, __version__

__all__ = ["Engine", "GpuError", "Planner", "__version__"]
