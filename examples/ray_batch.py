#!/usr/bin/env python3
"""Batch inference of RS-Net over many images or ROS 2 bags on Ray Data.

Images: folders, files or URIs (s3://bucket/frames/) of PNG/JPEG, one Parquet row each:
``path``, then the predictions (``label`` terrain class, ``mu`` friction, ``ood_score``,
``ood_outlier``, ``spectrum`` 1550 float32, 427.6-1061.6 nm) and ``error``. Bags (``--topic``
given): .mcap / .db3 files or bag directories, one row per message of the image topic, keyed by
``bag``, ``topic``, ``index``, ``log_time``, ``stamp``, ``frame_id``; each bag is split into read
tasks by time range, so one long bag spreads over every worker.

    python examples/ray_batch.py data/test_subset/img -o out/spectra.parquet
    python examples/ray_batch.py drive.mcap --topic /camera/image_raw -o out/drive.parquet

An image or message that cannot be read is a row with ``error`` (what and why) and null
predictions; the job goes on (``--fail-on-error`` aborts instead). The output is written to a
hidden folder beside ``-o`` and renamed into place when complete; a non-empty ``-o`` is refused
unless ``--overwrite``, which replaces it. Exit status: 0 every row good, 1 finished with bad
rows (as ``rsnet infer``), 2 usage or a refused output, 3 the job failed and wrote nothing.

Workers and threads default from the cluster's CPUs (one worker per node, its CPUs as the
engine's threads); ``--workers``/``--threads`` override. With ``--backend gpu`` give
``--num-gpus`` (GPUs per worker, e.g. 1, or 0.5 for two workers on one GPU) so Ray places the
workers on GPU nodes. The same script runs unchanged on a multi-node cluster: ``--address
auto`` (on a cluster node) or ``ray://head:10001``, or ``RAY_ADDRESS``; inputs every node can
read (object storage, a shared file system), the output on shared storage, and the ``rsnet``
package on every node (``pip install ./bindings/python``, or a wheel in a ``runtime_env``).
"""

import argparse
import os
import sys
import time

import ray

import rsnet.ray as rr


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("inputs", nargs="+",
                    help="image folders, files or URIs; with --topic, bag files or directories")
    ap.add_argument("-o", "--output", required=True, help="Parquet output folder (or URI)")
    ap.add_argument("--topic", default=None,
                    help="read the inputs as ROS 2 bags (MCAP, .db3), this image topic")
    ap.add_argument("--overwrite", action="store_true", help="replace a non-empty output")
    ap.add_argument("--fail-on-error", action="store_true",
                    help="abort at the first unreadable image or message (writes nothing)")
    ap.add_argument("--batch-size", type=int, default=64, help="images per engine call")
    ap.add_argument("--workers", "--concurrency", dest="workers", type=int, default=None,
                    help="engines (Ray actors); default one per node")
    ap.add_argument("--threads", type=int, default=None,
                    help="the engine's threads per worker; default the node's CPUs / its workers")
    ap.add_argument("--num-cpus", type=float, default=None,
                    help="CPUs a worker reserves (default its threads less 0.1 kept for reading)")
    ap.add_argument("--num-gpus", type=float, default=0.0,
                    help="GPUs a worker reserves (with --backend gpu)")
    ap.add_argument("--backend", default="auto", choices=["auto", "cpu", "gpu"])
    ap.add_argument("--weights", default=None, help="weights file (default: the bundled one)")
    ap.add_argument("--frames-per-task", type=int, default=rr.FRAMES_PER_TASK,
                    help="frames of a bag per read task (bags are split into tasks of about this)")
    ap.add_argument("--address", default=None,
                    help="Ray cluster to join (auto, ray://host:10001); default $RAY_ADDRESS or a local instance")
    a = ap.parse_args(argv)
    for name in ("batch_size", "workers", "threads", "frames_per_task"):
        v = getattr(a, name)
        if v is not None and v < 1:
            ap.error(f"--{name.replace('_', '-')} must be at least 1")
    if a.backend == "gpu" and a.num_gpus <= 0:
        print("ray_batch: note: --backend gpu without --num-gpus: Ray does not place the "
              "workers on GPUs (give --num-gpus 1)", file=sys.stderr)
    inputs = [os.path.abspath(p) if "://" not in p else p for p in a.inputs]
    try:
        rr.check_output(a.output, a.overwrite)  # before Ray starts: a refusal is immediate
    except rr.OutputExistsError as e:
        print(f"ray_batch: error: {e}", file=sys.stderr)
        return 2
    if a.address is None and "RAY_ADDRESS" not in os.environ:
        ray.init(include_dashboard=False)  # a local instance
    else:
        ray.init(address=a.address)
    try:
        try:
            res = rr.Resources.for_cluster(a.workers, a.threads, a.num_cpus, a.num_gpus)
        except ValueError as e:
            print(f"ray_batch: error: {e}", file=sys.stderr)
            return 2
        common = dict(res=res, weights=a.weights, backend=a.backend, batch_size=a.batch_size,
                      fail_on_error=a.fail_on_error)
        if a.topic is None:
            ds = rr.predict_images(inputs, **common)
        else:
            ds = rr.predict_bags(inputs, a.topic, frames_per_task=a.frames_per_task, **common)
        t0 = time.perf_counter()
        try:
            s = rr.write_parquet(ds, a.output, a.overwrite)
        except rr.OutputExistsError as e:
            print(f"ray_batch: error: {e}", file=sys.stderr)
            return 2
        except Exception as e:  # noqa: BLE001 - Ray wraps the workers' errors
            bad = rr.bad_input(e)
            why = f"--fail-on-error: {bad}" if bad else (str(e).strip().splitlines() or [repr(e)])[-1]
            print(f"ray_batch: error: {why}; nothing written to {a.output}", file=sys.stderr)
            return 3
        seconds = time.perf_counter() - t0
    finally:
        ray.shutdown()
    print(
        f"ray_batch: {s.rows} rows, {s.bad} bad, in {seconds:.1f} s ({s.rows / max(seconds, 1e-9):.1f} "
        f"images/s, {res.workers} workers x {res.threads} threads, engine start-up included) "
        f"-> {s.output}",
        file=sys.stderr,
    )
    return 1 if s.bad else 0


if __name__ == "__main__":
    sys.exit(main())
