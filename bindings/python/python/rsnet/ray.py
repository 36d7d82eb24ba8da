"""RS-Net batch inference on Ray Data: image files and ROS 2 bags in, one Parquet row per image
or frame out.

Built for logs that are never all clean: an image or bag message that cannot be read becomes a
row with an ``error`` (what and why) and null outputs, and the job goes on (``fail_on_error``
aborts instead). Output is written to a temporary folder beside the target and renamed into
place once complete, so a failed run leaves nothing that looks like a result, and a non-empty
target is refused unless ``overwrite`` (which replaces it, never appends).

>>> import rsnet.ray as rr
>>> plan = rr.Resources.for_cluster()                       # workers, threads from the CPUs
>>> ds = rr.predict_images(["data/test_subset/img"], plan)   # or rr.predict_bags(bags, topic, plan)
>>> summary = rr.write_parquet(ds, "out/preds.parquet")      # Summary(rows, bad, seconds, output)

A bag is split into read tasks by time range (:func:`bag_tasks`, from the topic's log times,
so one long bag spreads over every worker); each task is read by the crate's own reader
(:class:`rsnet.BagReader`) inside the worker that runs the network on it, so frames never
travel through Ray's object store.

The output columns are defined once, in :data:`PREDICTIONS` (one line per engine output).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import time
import uuid
from dataclasses import dataclass
from typing import Iterable, List, Optional, Sequence

import numpy as np

BANDS = 1550

#: The engine's outputs as columns: (column, Arrow type name, key of ``Engine.infer``'s
#: dict). A new output is one line here; an output the weights lack is a null column.
PREDICTIONS = [
    ("label", "string", "terrain"),
    ("mu", "float32", "friction"),
    ("ood_score", "float32", "ood_score"),
    ("ood_outlier", "bool", "ood_outlier"),
    ("spectrum", f"float32[{BANDS}]", "spectrum"),
]

#: What identifies an image row / a bag frame row (before the predictions), with types.
IMAGE_KEYS = [("path", "string")]
BAG_KEYS = [
    ("bag", "string"),
    ("topic", "string"),
    ("index", "int64"),       # position among the topic's messages (the whole topic's)
    ("log_time", "int64"),    # receive time, ns since the epoch
    ("stamp", "int64"),       # header stamp, ns
    ("frame_id", "string"),
]

#: The file extensions read from a folder (as ``ray.data.read_images``): other files in it
#: are not inputs; a file with one of these that is not an image is an error row.
IMAGE_EXTENSIONS = ["png", "jpg", "jpeg", "PNG", "JPG", "JPEG"]

#: CPUs a read task reserves: reading bytes is I/O, and a node whose CPUs the workers hold
#: must still be able to run one (else Ray waits forever).
READ_CPUS = 0.1

#: Frames a bag read task holds by default (a long bag is split into tasks of about this
#: many; a short one into one task per worker, so it still spreads).
FRAMES_PER_TASK = 256


class BadInputError(RuntimeError):
    """An input that could not be read, with ``fail_on_error``: the job aborts."""


class OutputExistsError(FileExistsError):
    """The output path holds data and ``overwrite`` was not given."""


def _arrow_type(name: str):
    import pyarrow as pa

    if name.startswith("float32["):
        return pa.list_(pa.float32(), int(name[len("float32["):-1]))
    return {"string": pa.string(), "float32": pa.float32(), "bool": pa.bool_(),
            "int64": pa.int64()}[name]


def schema(keys=IMAGE_KEYS):
    """The Arrow schema of the output rows for ``keys`` (IMAGE_KEYS or BAG_KEYS)."""
    import pyarrow as pa

    fields = [(k, t) for k, t in keys] + [(c, t) for c, t, _ in PREDICTIONS] + [("error", "string")]
    return pa.schema([(n, _arrow_type(t)) for n, t in fields])


def _quiet_worker(threads: Optional[int]):
    """Worker process set-up, before the engine exists: the network's threads, and no
    libwayland "XDG_RUNTIME_DIR is invalid" from wgpu probing its GL backend (the package
    sets that on import too; a worker imports it later than this)."""
    if threads:
        # rayon reads this when its pool starts, at the engine's first batch
        os.environ["RAYON_NUM_THREADS"] = str(int(threads))
    os.environ.setdefault("XDG_RUNTIME_DIR", tempfile.gettempdir())


@dataclass
class Resources:
    """How a job uses the cluster: ``workers`` engines of ``threads`` threads each, each
    worker reserving ``num_cpus`` CPUs (and ``num_gpus`` GPUs) of Ray's."""

    workers: int
    threads: int
    num_cpus: float
    num_gpus: float = 0.0

    @staticmethod
    def for_cluster(workers: Optional[int] = None, threads: Optional[int] = None,
                    num_cpus: Optional[float] = None, num_gpus: float = 0.0) -> "Resources":
        """Defaults from the running cluster (``ray.init`` first): threads = the smallest
        node's CPUs / workers per node, workers = one per node; a worker reserves its threads
        less READ_CPUS, so a node full of workers can still run a read task. With GPUs
        (``num_gpus`` > 0) a worker runs one thread by default (the GPU does the work)."""
        import ray

        cpus = [n["Resources"].get("CPU", 0.0) for n in ray.nodes()
                if n.get("Alive") and n["Resources"].get("CPU", 0.0) > 0]
        if not cpus:
            raise RuntimeError("the Ray cluster has no node with CPUs")
        smallest = int(min(cpus))
        if threads is None:
            if num_gpus > 0:
                threads = 1
            elif workers is None:
                threads = max(1, smallest)
            else:
                # spread over the nodes: workers per node share its CPUs
                per_node = math.ceil(workers / len(cpus))
                threads = max(1, smallest // per_node)
        if threads < 1:
            raise ValueError(f"threads must be at least 1, got {threads}")
        if workers is None:
            workers = max(1, sum(int(c) // threads for c in cpus)) if num_gpus == 0 else \
                max(1, int(ray.cluster_resources().get("GPU", 0) / num_gpus))
        if workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        if num_cpus is None:
            num_cpus = max(READ_CPUS, threads - READ_CPUS)
        total = sum(cpus)
        if workers * num_cpus + READ_CPUS > total + 1e-9:
            raise ValueError(
                f"{workers} workers reserving {num_cpus:g} CPUs each leave none of the cluster's "
                f"{total:g} CPUs for reading (a read task takes {READ_CPUS}); lower workers or num_cpus"
            )
        return Resources(workers=workers, threads=threads, num_cpus=num_cpus, num_gpus=num_gpus)


class _Predictor:
    """The engine of one worker, and the rows of a batch of images some of which are bad."""

    def __init__(self, weights=None, backend="auto", threads=None, fail_on_error=False,
                 batch_size=64):
        _quiet_worker(threads)
        import pyarrow as pa
        import rsnet

        self.pa = pa
        self.rsnet = rsnet
        self.engine = rsnet.Engine(weights=weights, backend=backend)
        self.fail_on_error = fail_on_error
        self.batch_size = batch_size

    def _infer(self, images: List[np.ndarray], errors: List[Optional[str]], names):
        """Engine outputs of the good images; a batch the engine refuses is retried one image
        at a time, so only the image at fault becomes an error row."""
        good = [i for i, e in enumerate(errors) if e is None]
        if not good:
            return good, {}
        try:
            return good, self.engine.infer([images[i] for i in good], batch_size=len(good))
        except ValueError:
            outs = []
            for i in good:
                try:
                    outs.append(self.engine.infer(images[i], batch_size=1))
                except ValueError as e:
                    errors[i] = f"{names[i]}: {e}"
            good = [i for i, e in enumerate(errors) if e is None]
            if not outs:
                return good, {}
            merged = {}
            for k, v in outs[0].items():
                if isinstance(v, np.ndarray):
                    merged[k] = np.concatenate([o[k] for o in outs])
                elif isinstance(v, list) and k != "labels":
                    merged[k] = [x for o in outs for x in o[k]]
                else:
                    merged[k] = v
            return good, merged

    def rows(self, keys: dict, key_types, images, errors, names):
        """The table of one batch: ``keys`` (column -> values) as given, the predictions
        (null where the row is bad or the weights lack the output), ``error``."""
        pa = self.pa
        if self.fail_on_error:
            bad = next((e for e in errors if e is not None), None)
            if bad is not None:
                raise BadInputError(bad)
        n = len(errors)
        good, out = self._infer(images, errors, names)
        mask = np.ones(n, bool)
        mask[good] = False  # True = null
        cols = {k: pa.array(list(keys[k]), type=_arrow_type(t)) for k, t in key_types}
        for col, tname, key in PREDICTIONS:
            typ = _arrow_type(tname)
            vals = out.get(key)
            if vals is None or not good:
                cols[col] = pa.nulls(n, typ)
            elif pa.types.is_fixed_size_list(typ):
                w = typ.list_size
                flat = np.zeros((n, w), np.float32)
                flat[good] = np.asarray(vals, np.float32).reshape(len(good), w)
                cols[col] = pa.FixedSizeListArray.from_arrays(
                    pa.array(flat.reshape(-1), type=typ.value_type), w, mask=pa.array(mask))
            else:
                full = [None] * n
                for i, v in zip(good, list(vals)):
                    full[i] = v.item() if hasattr(v, "item") else v
                cols[col] = pa.array(full, type=typ)
        cols["error"] = pa.array(errors, type=pa.string())
        return pa.table(cols)


class ImagePredictor(_Predictor):
    """``map_batches`` callable over ``read_binary_files`` rows (``bytes``, ``path``): each
    image is decoded by the crate (:func:`rsnet.read_image`, as the CLI decodes it)."""

    def __call__(self, batch):
        paths = [str(p) for p in batch["path"]]
        images, errors = [], []
        for data, path in zip(batch["bytes"], paths):
            try:
                images.append(self.rsnet.read_image(bytes(data), name=path))
                errors.append(None)
            except (ValueError, OSError) as e:
                images.append(None)
                errors.append(str(e))
        return self.rows({"path": paths}, IMAGE_KEYS, images, errors, paths)


class BagPredictor(_Predictor):
    """``map_batches`` callable over :func:`bag_tasks` rows (one ``task`` JSON each): reads the
    task's time range of the bag and yields the rows of each ``batch_size`` frames."""

    def __call__(self, batch):
        for task in batch["task"]:
            yield from self._task(json.loads(task))

    def _task(self, t):
        keys = {k: [] for k, _ in BAG_KEYS}
        images, errors = [], []

        def add(index=None, log_time=None, stamp=None, frame_id=None, image=None, error=None):
            for k, v in (("bag", t["bag"]), ("topic", t["topic"]), ("index", index),
                         ("log_time", log_time), ("stamp", stamp), ("frame_id", frame_id)):
                keys[k].append(v)
            images.append(image)
            errors.append(error)

        def flush():
            names = [f"{t['bag']} {t['topic']} message {i}" for i in keys["index"]]
            table = self.rows(keys, BAG_KEYS, images, errors, names)
            for v in keys.values():
                v.clear()
            images.clear()
            errors.clear()
            return table

        if t.get("error"):
            add(error=t["error"])
            yield flush()
            return
        try:
            reader = self.rsnet.BagReader(t["bag"], t["topic"])
            frames = reader.read(t["start_ns"], t["end_ns"], first_index=t["first_index"])
            for f in frames:
                add(f["index"], f["log_time"], f["stamp"], f["frame_id"], f["image"], f["error"])
                if len(errors) >= self.batch_size:
                    yield flush()
        except (ValueError, OSError, RuntimeError) as e:
            if isinstance(e, BadInputError):
                raise
            # the bag became unreadable (or went away) after it was planned
            add(error=f"{t['bag']}: {e}")
        if errors:
            yield flush()


def bag_tasks(bags: Sequence[str], topic: str, workers: int = 1,
              frames_per_task: int = FRAMES_PER_TASK) -> List[dict]:
    """Read tasks over ``bags``' ``topic``: each bag split by time range into tasks of about
    ``frames_per_task`` frames (at least ``workers`` tasks over all bags where there are
    frames enough), from the topic's log times (no frame is decoded here). A task is a dict:
    ``bag``, ``topic``, ``start_ns``/``end_ns`` (None: unbounded), ``first_index`` (the count
    of the topic's messages before ``start_ns``), ``frames``; a bag that cannot be opened is
    one task with an ``error``, which becomes an error row."""
    import rsnet

    if frames_per_task < 1:
        raise ValueError(f"frames_per_task must be at least 1, got {frames_per_task}")
    opened = []
    for bag in bags:
        try:
            r = rsnet.BagReader(bag, topic)
            opened.append((bag, r.log_times(), None))
        except (ValueError, OSError, RuntimeError) as e:
            opened.append((bag, None, f"{bag}: {e}"))
    total = sum(len(t) for _, t, _ in opened if t is not None)
    per_task = frames_per_task
    if total and workers > 1:
        per_task = max(1, min(per_task, math.ceil(total / workers)))
    tasks = []
    for bag, times, err in opened:
        if err is not None:
            tasks.append(dict(bag=bag, topic=topic, start_ns=None, end_ns=None, first_index=0,
                              frames=0, error=err))
            continue
        n = len(times)
        k = max(1, math.ceil(n / per_task))
        cuts = [0]
        for j in range(1, k):
            i = max(j * n // k, cuts[-1] + 1)
            # messages logged at the same time stay in one task (a range splits by time)
            while i < n and times[i] == times[i - 1]:
                i += 1
            if i < n:
                cuts.append(i)
        for j, i in enumerate(cuts):
            end = cuts[j + 1] if j + 1 < len(cuts) else n
            tasks.append(dict(
                bag=bag, topic=topic,
                # the first task is open below and the last above: a message whose chunk
                # lost its index is still read (and reported) by one of them
                start_ns=None if j == 0 else int(times[i]),
                end_ns=None if end == n else int(times[end]),
                first_index=i, frames=end - i, error=None,
            ))
    return tasks


def _map_kwargs(res: Resources, weights, backend, batch_size, fail_on_error):
    import ray

    return dict(
        fn_constructor_kwargs={"weights": weights, "backend": backend, "threads": res.threads,
                               "fail_on_error": fail_on_error, "batch_size": batch_size},
        compute=ray.data.ActorPoolStrategy(size=res.workers),
        num_cpus=res.num_cpus,
        num_gpus=res.num_gpus,
    )


def predict_images(inputs: Sequence[str], res: Resources, weights=None, backend="auto",
                   batch_size=64, fail_on_error=False):
    """The dataset of predictions over image files, folders or URIs (lazy)."""
    import ray

    ds = ray.data.read_binary_files(list(inputs), include_paths=True,
                                    file_extensions=IMAGE_EXTENSIONS,
                                    num_cpus=READ_CPUS)
    return ds.map_batches(ImagePredictor, batch_size=batch_size, batch_format="numpy",
                          **_map_kwargs(res, weights, backend, batch_size, fail_on_error))


def predict_bags(bags: Sequence[str], topic: str, res: Resources, weights=None, backend="auto",
                 batch_size=64, fail_on_error=False, frames_per_task=FRAMES_PER_TASK):
    """The dataset of predictions over the ``topic`` frames of ROS 2 bags (lazy): one row per
    message, keyed by ``bag``, ``topic``, ``index``, ``log_time``, ``stamp``, ``frame_id``."""
    import ray

    tasks = bag_tasks(bags, topic, res.workers, frames_per_task)
    items = [{"task": json.dumps(t)} for t in tasks]
    ds = ray.data.from_items(items, override_num_blocks=len(items))
    return ds.map_batches(BagPredictor, batch_size=1, batch_format="numpy",
                          **_map_kwargs(res, weights, backend, batch_size, fail_on_error))


@dataclass
class Summary:
    """What :func:`write_parquet` wrote."""

    rows: int
    bad: int
    seconds: float
    output: str


def _fs(output: str):
    import pyarrow.fs as pafs

    if "://" in output:
        fs, path = pafs.FileSystem.from_uri(output)
        scheme = output.split("://", 1)[0]
        return fs, path.rstrip("/"), (lambda p: f"{scheme}://{p}")
    return pafs.LocalFileSystem(), os.path.abspath(output), (lambda p: p)


def _exists_nonempty(fs, path) -> bool:
    import pyarrow.fs as pafs

    info = fs.get_file_info(path)
    if info.type == pafs.FileType.NotFound:
        return False
    if info.type == pafs.FileType.Directory:
        return bool(fs.get_file_info(pafs.FileSelector(path, recursive=False)))
    return True


def _remove(fs, path):
    import pyarrow.fs as pafs

    info = fs.get_file_info(path)
    if info.type == pafs.FileType.Directory:
        fs.delete_dir(path)
    elif info.type != pafs.FileType.NotFound:
        fs.delete_file(path)


def check_output(output: str, overwrite: bool = False):
    """Refuses (OutputExistsError) an output that holds data, unless ``overwrite``."""
    fs, path, _ = _fs(output)
    if not overwrite and _exists_nonempty(fs, path):
        raise OutputExistsError(
            f"{output} exists and is not empty: pass overwrite (--overwrite) to replace it "
            "(a run never adds to an earlier run's rows)")


def write_parquet(ds, output: str, overwrite: bool = False) -> Summary:
    """Runs ``ds`` into Parquet at ``output``: written to a hidden temporary folder beside it,
    then renamed into place (replacing what was there with ``overwrite``; refused without it
    when ``output`` holds data). A run that fails removes its temporary folder and leaves
    ``output`` as it was."""
    import pyarrow.dataset as pads
    import pyarrow.fs as pafs

    check_output(output, overwrite)
    fs, path, uri = _fs(output)
    parent, name = os.path.split(path)
    tag = f"{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp = f"{parent}/.{name}.tmp-{tag}"
    fs.create_dir(parent, recursive=True)
    t0 = time.perf_counter()
    try:
        # Writing is I/O: it must not wait for the workers to give their CPUs back.
        ds.write_parquet(uri(tmp), ray_remote_args={"num_cpus": READ_CPUS})
        seconds = time.perf_counter() - t0
        if fs.get_file_info(tmp).type == pafs.FileType.NotFound:
            fs.create_dir(tmp)  # no rows: an empty dataset, still in place
        files = [f.path for f in fs.get_file_info(pafs.FileSelector(tmp, recursive=True))
                 if f.type == pafs.FileType.File and f.path.endswith(".parquet")]
        if files:
            errors = pads.dataset(files, format="parquet", filesystem=fs).to_table(
                columns=["error"]).column("error")
            rows, bad = len(errors), len(errors) - errors.null_count
        else:
            rows, bad = 0, 0
        # In place: move what was there aside first, so the target is never a mix of runs.
        old = None
        if fs.get_file_info(path).type != pafs.FileType.NotFound:
            old = f"{parent}/.{name}.old-{tag}"
            fs.move(path, old)
        fs.move(tmp, path)
        if old is not None:
            _remove(fs, old)
    except BaseException:
        try:
            _remove(fs, tmp)
        except OSError:
            pass
        raise
    return Summary(rows=rows, bad=bad, seconds=seconds, output=output)


def bad_input(e: BaseException) -> Optional[str]:
    """The message of the BadInputError behind a Ray error (fail_on_error), if that is what
    stopped the job. Ray hands the driver the worker's error as text (its traceback), so the
    text is searched when the exception itself is not there."""
    import re

    seen = set()
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        # Ray's error is also an instance of the worker's exception class, but its text is
        # the worker's whole traceback: take the one line that names the bad input.
        text = re.sub(r"\x1b\[[0-9;]*m", "", str(e))
        m = re.search(r"BadInputError: (.+)", text)
        if m:
            return m.group(1).strip()
        if isinstance(e, BadInputError):
            lines = [l.strip() for l in text.splitlines() if l.strip()]
            return lines[-1] if lines else repr(e)
        cause = getattr(e, "cause", None)
        e = cause if isinstance(cause, BaseException) else (e.__cause__ or e.__context__)
    return None


__all__ = [
    "BAG_KEYS", "BadInputError", "BagPredictor", "IMAGE_KEYS", "ImagePredictor",
    "OutputExistsError", "PREDICTIONS", "Resources", "Summary", "bad_input", "bag_tasks",
    "check_output", "predict_bags", "predict_images", "schema", "write_parquet",
]
