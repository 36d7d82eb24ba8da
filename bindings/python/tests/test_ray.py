"""examples/ray_batch.py on a local Ray instance over data/test_subset: its Parquet rows
equal the CLI's outputs."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import IMAGES, REPO, SUBSET

pytest.importorskip("ray", reason="ray is not installed (pip install 'ray[data]' to run the Ray Data example test)")
pq = pytest.importorskip("pyarrow.parquet", reason="pyarrow is not installed")

TOL = 1e-6


@pytest.mark.parametrize("workers", [2])
def test_ray_batch_parquet_equals_cli(cli_infer, tmp_path, workers):
    out = tmp_path / "spectra.parquet"
    env = dict(os.environ, RAY_ENABLE_UV_RUN_RUNTIME_ENV="0")
    env.pop("RAY_ADDRESS", None)
    p = subprocess.run(
        [sys.executable, str(REPO / "examples" / "ray_batch.py"), str(SUBSET / "img"),
         "-o", str(out), "--batch-size", "16", "--concurrency", str(workers), "--num-cpus", "0.5", "--backend", "cpu"],
        capture_output=True, text=True, env=env, timeout=900,
    )
    assert p.returncode == 0, p.stderr[-4000:]
    table = pq.read_table(out)
    assert set(table.column_names) >= {"path", "label", "mu", "ood_score", "ood_outlier", "spectrum"}
    rows = table.to_pylist()
    assert sorted(Path(r["path"]).name for r in rows) == sorted(p.name for p in IMAGES)
    for r in rows:
        cli = cli_infer[Path(r["path"]).name]
        assert r["label"] == cli["terrain"]["label"]
        assert abs(r["mu"] - cli["friction"]) <= TOL
        assert abs(r["ood_score"] - cli["ood"]["score"]) <= TOL * max(1.0, abs(cli["ood"]["score"]))
        assert r["ood_outlier"] == cli["ood"]["outlier"]
        assert len(r["spectrum"]) == 1550
        np.testing.assert_allclose(np.asarray(r["spectrum"], np.float32), cli["spectrum"], rtol=0, atol=TOL)
