"""RS-Net: RGB terrain patches to 1550-band spectral signatures, terrain classes, friction
and an out-of-distribution score; terrain cost maps and a Smooth-MPPI planner.

The work is done by the ``rsnet`` Rust crate (CPU kernels and WGSL on wgpu); this package
is its Python face, numpy in and out:

>>> import numpy as np, rsnet
>>> engine = rsnet.Engine()                       # bundled trained weights
>>> out = engine.infer(np.zeros((64, 64, 3), np.uint8))
>>> out["spectrum"].shape, out["terrain"][0], float(out["friction"][0])

``rsnet.map_image`` runs ``rsnet map``'s pipeline on a frame (segments, crops, the
network, the ground cost grid and its layers); ``rsnet.Planner`` plans over cost maps;
``rsnet.RobotLoop`` is the frame → control loop (the GPU robot loop, or the CPU). Bad
input raises ``ValueError``, files that cannot be read ``FileNotFoundError`` /
``PermissionError`` / ``OSError``, GPU failures ``rsnet.GpuError``.

``rsnet.BagReader(path, topic)`` reads the image frames of a ROS 2 bag (MCAP or .db3) with
the crate's reader; ``rsnet.read_image`` decodes an image file or its bytes as the CLI does.
``rsnet.QuadrupedMpc`` is the crate's friction-cone MPC (stance-foot forces from the body
state, feet, contacts and a friction coefficient per foot); ``rsnet.go1`` (needs ``mujoco``)
walks an articulated Go1 in MuJoCo with it. ``rsnet.ray`` (needs ``ray[data]``) runs the engine over images and bags on Ray Data.
"""

import os as _os
import tempfile as _tempfile

# wgpu probes its GL backend (EGL over Wayland) when it looks for an adapter, and libwayland
# prints "XDG_RUNTIME_DIR is invalid or not set" when that is unset (headless machines, Ray
# workers); the package never presents to a window, so give it a harmless value, as the CLI
# does.
_os.environ.setdefault("XDG_RUNTIME_DIR", _tempfile.gettempdir())

from ._rsnet import (  # noqa: E402
    BagReader,
    Engine,
    GpuError,
    Planner,
    QuadrupedMpc,
    RobotLoop,
    __version__,
    map_image,
    read_image,
)

__all__ = [
    "BagReader",
    "Engine",
    "GpuError",
    "Planner",
    "QuadrupedMpc",
    "RobotLoop",
    "__version__",
    "map_image",
    "read_image",
]
