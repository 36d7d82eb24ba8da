#!/usr/bin/env python3
"""Batch inference of RS-Net over many images on Ray Data.

Reads a folder (or files, or URIs such as s3://bucket/frames/) of PNG/JPEG images with
``ray.data.read_images``, runs them through ``rsnet.Engine`` in ``map_batches`` (a callable
class: one engine per worker, loaded once), and writes Parquet with one row per image:
``path``, ``label`` (terrain class), ``mu`` (friction), ``ood_score``, ``ood_outlier`` and
``spectrum`` (1550 float32, 427.6-1061.6 nm).

    python examples/ray_batch.py data/test_subset/img -o out/spectra.parquet \
        --batch-size 32 --concurrency 2

The same script runs unchanged on a multi-node cluster: pass ``--address auto`` (on a
cluster node) or ``--address ray://head:10001``, or set ``RAY_ADDRESS``; give inputs every
node can read (object storage, a shared file system) and an output on shared storage. Each
node needs the ``rsnet`` package (``pip install ./bindings/python``, or a wheel in a
``runtime_env``).
"""

import argparse
import os
import sys
import time

import numpy as np
import pyarrow as pa
import ray

BANDS = 1550


class RsnetPredictor:
    """One ``rsnet.Engine`` per Ray worker; each call runs one batch of images."""

    def __init__(self, weights=None, backend="auto"):
        import rsnet

        self.engine = rsnet.Engine(weights=weights, backend=backend)
        if self.engine.labels is None:
            raise ValueError(f"weights {weights!r} have no terrain head: label needs one")

    def __call__(self, batch):
        images = batch["image"]
        # equal-sized images come as one (N, H, W, 3) array, mixed sizes as an object array
        if images.dtype == object:
            images = list(images)
        out = self.engine.infer(images, batch_size=len(images))
        n = len(out["terrain"])
        spectrum = pa.FixedSizeListArray.from_arrays(
            pa.array(out["spectrum"].reshape(-1), type=pa.float32()), BANDS
        )
        nan = np.full(n, np.nan, np.float32)
        return pa.table(
            {
                "path": pa.array(list(batch["path"]), type=pa.string()),
                "label": pa.array(out["terrain"], type=pa.string()),
                "mu": pa.array(out.get("friction", nan), type=pa.float32()),
                "ood_score": pa.array(out.get("ood_score", nan), type=pa.float32()),
                "ood_outlier": pa.array(out.get("ood_outlier", np.zeros(n, bool)), type=pa.bool_()),
                "spectrum": spectrum,
            }
        )


def build(inputs, weights=None, backend="auto", batch_size=64, concurrency=1, num_cpus=1.0,
          num_gpus=0.0):
    """The dataset of predictions (lazy; nothing runs until it is written or consumed)."""
    ds = ray.data.read_images(inputs, include_paths=True, mode="RGB")
    return ds.map_batches(
        RsnetPredictor,
        fn_constructor_kwargs={"weights": weights, "backend": backend},
        batch_size=batch_size,
        batch_format="numpy",
        concurrency=concurrency,
        num_cpus=num_cpus,
        num_gpus=num_gpus,
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("inputs", nargs="+", help="image folders, files or URIs (s3://, gs://, ...)")
    ap.add_argument("-o", "--output", required=True, help="Parquet output folder (or URI)")
    ap.add_argument("--batch-size", type=int, default=64, help="images per engine call")
    ap.add_argument("--concurrency", type=int, default=1, help="workers (one engine each)")
    ap.add_argument("--num-cpus", type=float, default=1.0, help="CPUs reserved per worker")
    ap.add_argument("--num-gpus", type=float, default=0.0, help="GPUs reserved per worker")
    ap.add_argument("--backend", default="auto", choices=["auto", "cpu", "gpu"])
    ap.add_argument("--weights", default=None, help="weights file (default: the bundled one)")
    ap.add_argument("--address", default=None,
                    help="Ray cluster to join (auto, ray://host:10001); default $RAY_ADDRESS or a local instance")
    a = ap.parse_args(argv)
    if a.batch_size < 1 or a.concurrency < 1:
        ap.error("--batch-size and --concurrency must be at least 1")
    inputs = [os.path.abspath(p) if "://" not in p else p for p in a.inputs]
    if a.address is None and "RAY_ADDRESS" not in os.environ:
        ray.init(include_dashboard=False)  # a local instance
    else:
        ray.init(address=a.address)
    try:
        # Workers hold their CPUs for the whole run; reading needs some too, or Ray waits forever.
        cpus = ray.cluster_resources().get("CPU", 0)
        if a.concurrency * a.num_cpus >= cpus:
            sys.exit(
                f"ray_batch: {a.concurrency} workers x {a.num_cpus} CPUs leave none of the "
                f"cluster's {cpus:g} CPUs to read images; lower --num-cpus or --concurrency"
            )
        ds = build(inputs, a.weights, a.backend, a.batch_size, a.concurrency, a.num_cpus, a.num_gpus)
        t0 = time.perf_counter()
        ds.write_parquet(a.output)
        seconds = time.perf_counter() - t0
        rows = ray.data.read_parquet(a.output).count()
    finally:
        ray.shutdown()
    print(
        f"ray_batch: wrote {rows} rows to {a.output} in {seconds:.1f} s "
        f"({rows / seconds:.1f} images/s, {a.concurrency} workers, engine start-up included)",
        file=sys.stderr,
    )


if __name__ == "__main__":
    main()
