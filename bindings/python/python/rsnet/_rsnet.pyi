"""Type stubs of rsnet's native module (re-exported by ``rsnet``)."""

from os import PathLike
from typing import Any, Dict, List, Literal, Mapping, Optional, Sequence, Tuple, TypedDict, Union

import numpy as np
import numpy.typing as npt

__version__: str

Backend = Literal["auto", "cpu", "gpu"]
StrPath = Union[str, "PathLike[str]"]
ImageBatch = Union[
    npt.NDArray[np.uint8],          # (H, W, 3) one image, or (N, H, W, 3) a batch
    Sequence[npt.NDArray[np.uint8]],  # images of any sizes, each (H, W, 3)
    npt.NDArray[np.float32],        # (N, 3, S, S), normalised (x/255 - 0.5)/0.5
]

class GpuError(RuntimeError):
    """A GPU failure: no usable adapter for backend="gpu", a lost device, out of GPU memory."""

class InferResult(TypedDict, total=False):
    spectrum: npt.NDArray[np.float32]        # (N, 1550)
    terrain_probs: npt.NDArray[np.float32]   # (N, K), with a terrain head
    labels: List[str]                        # K class names, with a terrain head
    terrain: List[str]                       # N class names, with a terrain head
    friction: npt.NDArray[np.float32]        # (N,), with a friction head (mu-hat)
    friction_lo: npt.NDArray[np.float32]     # (N,), the conservative bound mu_lo, when the weights carry it
    ood_score: npt.NDArray[np.float32]       # (N,), with OOD statistics
    ood_outlier: npt.NDArray[np.bool_]       # (N,), score > ood_threshold
    ood_threshold: float                     # the training split's 99th percentile
    backend: str                             # "cpu" or "gpu"
    trained: bool

class Engine:
    """The RS-Net network, loaded once and run on batches of RGB patches.

    weights: a weights file (engine .safetensors, reference-layout .safetensors or
    torch.save .pth); None takes the bundled trained default. backend: "auto", "cpu" or
    "gpu". precision: "f32" only for now (others raise ValueError).
    """

    def __init__(
        self,
        weights: Optional[StrPath] = None,
        backend: Backend = "auto",
        precision: Literal["f32"] = "f32",
    ) -> None: ...
    def infer(self, images: ImageBatch, batch_size: int = 16) -> InferResult:
        """Spectra, terrain class, friction and OOD score of each patch (GIL released)."""
    @property
    def wavelengths_nm(self) -> npt.NDArray[np.float32]:
        """Wavelength of each of the 1550 bands (nm)."""
    @property
    def labels(self) -> Optional[List[str]]: ...
    @property
    def trained(self) -> bool: ...
    @property
    def backend(self) -> Literal["cpu", "gpu"]: ...
    @property
    def backend_note(self) -> Optional[str]: ...
    @property
    def input_size(self) -> int: ...
    @property
    def source(self) -> str: ...
    @property
    def ood_threshold(self) -> Optional[float]: ...

class PlanResult(TypedDict, total=False):
    control: npt.NDArray[np.float32]          # (2,) [v m/s, w rad/s] to apply now
    controls: npt.NDArray[np.float32]         # (T, 2)
    trajectory: npt.NDArray[np.float32]       # (T + 1, 3) [x, y, theta] from the state
    best_trajectory: npt.NDArray[np.float32]  # (T + 1, 3), with config best_trajectory
    min_cost: float
    plan_cost: Optional[float]                # cost of `controls` (None without the fallback)
    plan_source: str                          # "weighted_mean" or "best_sample"
    reached_goal: bool                        # ends within config goal_tolerance
    distance_to_goal_m: float                 # from the last pose
    turns_back: bool                          # came closer than it ends, by > the tolerance
    cycle: int

CostMapInput = Union[StrPath, npt.NDArray[np.uint8]]

class RobotLoop:
    """The frame -> control loop for one camera: the GPU robot loop on a hardware adapter,
    else perception and the planner on the CPU. ``options`` takes ``rsnet map``'s other
    options by their request names (an unknown name is an error)."""

    def __init__(
        self,
        camera: Union[StrPath, Sequence[float]],
        image_size: Tuple[int, int],
        *,
        ground: Optional[Sequence[float]] = ...,
        options: Optional[Dict[str, Any]] = ...,
        planner: Optional[Dict[str, Any]] = ...,
        iters: int = ...,
        weights: Optional[StrPath] = ...,
        backend: str = ...,
    ) -> None: ...
    def step(
        self, image: npt.NDArray[np.uint8], start: Sequence[float], goal: Sequence[float]
    ) -> Dict[str, Any]: ...
    @property
    def backend(self) -> str: ...

class Planner:
    """Smooth-MPPI planning over a terrain cost map (CPU, or WGSL on a GPU).

    costmap: a map YAML path, or a uint8 (height, width) array of costmap_2d values whose
    row 0 is the origin row (lowest y), with resolution (m per cell) and origin (x, y).
    config: planner settings replacing the defaults (see ``help(rsnet.Planner)``).
    """

    def __init__(
        self,
        costmap: CostMapInput,
        resolution: Optional[float] = None,
        origin: Optional[Tuple[float, float]] = None,
        config: Optional[Mapping[str, Any]] = None,
        backend: Backend = "auto",
    ) -> None: ...
    def plan(
        self, state: Sequence[float], goal: Sequence[float]
    ) -> PlanResult:
        """One cycle from state (x, y, theta) towards goal (x, y) (GIL released)."""
    def set_costmap(
        self,
        costmap: CostMapInput,
        resolution: Optional[float] = None,
        origin: Optional[Tuple[float, float]] = None,
    ) -> None: ...
    def reset(self) -> None: ...
    @property
    def backend(self) -> str: ...
    @property
    def config(self) -> Dict[str, Any]: ...

class MapResult(TypedDict, total=False):
    # image-aligned (H, W), as label_ids.png / segment_ids.png
    label_ids: npt.NDArray[np.uint8]      # class index, 255 = none
    segment_ids: npt.NDArray[np.uint16]   # 65535 = no segment
    # the ground grid (rows, cols), row 0 = origin row, as layer_*.npy
    cost: npt.NDArray[np.uint8]           # costmap_2d values (rsnet.Planner takes it)
    label: npt.NDArray[np.float32]        # class index, NaN = none
    friction: npt.NDArray[np.float32]     # mu, NaN = none
    friction_lo: npt.NDArray[np.float32]  # conservative bound mu_lo, NaN = none
    ood: npt.NDArray[np.float32]          # OOD score, NaN = none
    points: npt.NDArray[np.uint32]        # point-cloud points per cell
    resolution: float                     # m per cell
    origin: Tuple[float, float]           # lower-left corner of cell (0, 0), m
    # as segments.json
    segments: List[Dict[str, Any]]        # its "segment_results"
    labels: List[str]
    class_costs: List[int]
    classified: int
    ood_outliers: int
    ood_threshold: Optional[float]
    ood_fraction: float
    warnings: List[str]
    patch_px: int
    crops_per_segment: int
    backend: str
    trained: bool
    ms: Dict[str, float]                  # per stage: segment, infer, fuse, project, total
    spectra: npt.NDArray[np.float32]      # (M, 1550), as spectra.f32
    cloud: Dict[str, Any]                 # with points: counts and the ground plane

Segmenter = Literal["slic", "felzenszwalb", "grid", "mask"]
FloatArray = Union[npt.NDArray[np.float32], npt.NDArray[np.float64]]

def map_image(
    image: Union[StrPath, npt.NDArray[np.uint8]],
    camera: Optional[Union[StrPath, Sequence[float]]] = None,
    *,
    segmenter: Optional[Segmenter] = None,
    segments: Optional[Union[StrPath, npt.NDArray[np.integer]]] = None,
    background: Optional[int] = None,
    cell: int = 64,
    slic_segments: Optional[int] = None,
    compactness: Optional[float] = None,
    slic_iters: Optional[int] = None,
    fh_scale: Optional[float] = None,
    fh_sigma: Optional[float] = None,
    fh_min_size: Optional[int] = None,
    merge_delta_e: Optional[float] = None,
    max_segments: Optional[int] = None,
    work_side: Optional[int] = None,
    crops: Optional[int] = None,
    patch_px: Optional[int] = None,
    batch: Optional[int] = None,
    costs: Optional[Mapping[str, int]] = None,
    outliers: Literal["unknown", "class"] = "unknown",
    resolution: float = 0.05,
    ground: Optional[Sequence[float]] = None,
    points: Optional[Union[StrPath, FloatArray]] = None,
    ground_distance: Optional[float] = None,
    max_height: Optional[float] = None,
    engine: Optional[Engine] = None,
) -> MapResult:
    """One frame through ``rsnet map``'s pipeline (the same library code, the same
    defaults); see ``help(rsnet.map_image)``. The GIL is released while it runs."""

def read_image(source: Union[StrPath, bytes], name: Optional[StrPath] = None) -> npt.NDArray[np.uint8]:
    """An image file or its bytes decoded as the CLI decodes them, (H, W, 3) uint8;
    ValueError for content that is not a readable PNG/JPEG within the crate's limits."""

class BagFrame(TypedDict):
    image: Optional[npt.NDArray[np.uint8]]   # (H, W, 3); None when error is set
    index: Optional[int]                     # position among the topic's messages
    log_time: Optional[int]                  # receive time, ns since the epoch
    stamp: Optional[int]                     # header stamp, ns
    frame_id: Optional[str]
    error: Optional[str]                     # what could not be read and why

class BagFrames:
    def __iter__(self) -> "BagFrames": ...
    def __next__(self) -> BagFrame: ...

class BagReader:
    """The image frames of one topic of a ROS 2 bag (.mcap, .db3 or a bag directory)."""
    def __init__(self, path: StrPath, topic: str) -> None: ...
    @property
    def path(self) -> str: ...
    @property
    def topic(self) -> str: ...
    @property
    def type_name(self) -> str: ...
    @property
    def message_count(self) -> Optional[int]: ...
    @property
    def time_range(self) -> Optional[Tuple[int, int]]:
        """(first, last) log time in ns of the topic's messages."""
    def log_times(self) -> npt.NDArray[np.uint64]: ...
    def read(self, start_ns: Optional[int] = None, end_ns: Optional[int] = None,
             first_index: Optional[int] = None) -> BagFrames:
        """Messages logged in start_ns <= t < end_ns, in log-time order."""
    def __iter__(self) -> BagFrames: ...

class MpcResult(TypedDict):
    forces: npt.NDArray[np.float64]   # (4, 3) ground reaction force on the body per foot, N, world
    plan: npt.NDArray[np.float64]     # (horizon, 4, 3)
    solved: bool
    status: str                       # "solved" or why not
    fallback: bool
    iterations: int
    build_ms: float
    solve_ms: float

class QuadrupedMpc:
    """The crate's friction-cone MPC (Clarabel, exact second-order cones or the pyramid).

    mass (kg) and inertia (3 diagonal values or a 3x3 matrix, kg m^2) are the controller's
    nominal single-rigid-body model. Legs in Unitree's order FR, FL, RR, RL.
    """
    def __init__(
        self,
        mass: float = 12.0,
        inertia: Optional[Any] = None,
        horizon: int = 10,
        dt: float = 0.05,
        cone: Literal["exact", "pyramid"] = "exact",
        f_max: float = 150.0,
        state_weights: Optional[Sequence[float]] = None,
    ) -> None: ...
    def solve(
        self,
        pos: Sequence[float],
        rpy: Sequence[float],
        vel: Sequence[float],
        omega: Sequence[float],
        feet: Any,
        contacts: Any,
        mu: Union[float, Sequence[float]],
        vel_x: float = 0.5,
        vel_y: float = 0.0,
        yaw_rate: float = 0.0,
        height: float = 0.32,
    ) -> MpcResult:
        """feet: (4, 3) foot minus CoM, world frame; contacts: (4,) or (k, 4) stance flags."""
    def reset(self) -> None: ...
    @property
    def mass(self) -> float: ...
    @property
    def horizon(self) -> int: ...
    @property
    def dt(self) -> float: ...
    @property
    def state_weights(self) -> List[float]: ...
