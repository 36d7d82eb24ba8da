"""RS-Net: RGB terrain patches to 1550-band spectral signatures, terrain classes, friction
and an out-of-distribution score; terrain cost maps and a Smooth-MPPI planner.

The work is done by the ``rsnet`` Rust crate (CPU kernels and WGSL on wgpu); this package
is its Python face, numpy in and out:

>>> import numpy as np, rsnet
>>> engine = rsnet.Engine()                       # bundled trained weights
>>> out = engine.infer(np.zeros((64, 64, 3), np.uint8))
>>> out["spectrum"].shape, out["terrain"][0], float(out["friction"][0])

``rsnet.map_image`` runs ``rsnet map``'s pipeline on a frame (segments, crops, the
network, the ground cost grid and its layers); ``rsnet.Planner`` plans over cost maps. Bad
input raises ``ValueError``, files that cannot be read ``FileNotFoundError`` /
``PermissionError`` / ``OSError``, GPU failures ``rsnet.GpuError``.
"""

from ._rsnet import Engine, GpuError, Planner, __version__, map_image

__all__ = ["Engine", "GpuError", "Planner", "__version__", "map_image"]
