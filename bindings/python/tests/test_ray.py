"""examples/ray_batch.py on a local Ray instance: over data/test_subset its Parquet rows equal
the CLI's outputs; bad files become error rows (exit 1) and --fail-on-error aborts writing
nothing (exit 3); a rerun is refused (exit 2) or, with --overwrite, replaces, never adds;
bags (MCAP with a corrupt chunk, .db3) are split over two workers and their rows equal
Engine.infer on the frames."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import IMAGES, REPO, SUBSET

pytest.importorskip("ray", reason="ray is not installed (pip install 'ray[data]' to run the Ray Data example test)")
pq = pytest.importorskip("pyarrow.parquet", reason="pyarrow is not installed")

TOL = 1e-6


def ray_batch(*args, timeout=900):
    env = dict(os.environ, RAY_ENABLE_UV_RUN_RUNTIME_ENV="0")
    env.pop("RAY_ADDRESS", None)
    env.pop("XDG_RUNTIME_DIR", None)  # as on a headless node: the package must keep wgpu quiet
    return subprocess.run(
        [sys.executable, str(REPO / "examples" / "ray_batch.py"), *map(str, args)],
        capture_output=True, text=True, env=env, timeout=timeout,
    )


def summary_line(p):
    lines = [l for l in p.stderr.splitlines() if l.startswith("ray_batch: ")]
    assert lines, p.stderr[-4000:]
    return lines[-1]


def siblings(out: Path):
    """What a run left beside its output (temporary or set-aside folders would show here)."""
    return sorted(p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}"))


def test_ray_batch_parquet_equals_cli(cli_infer, tmp_path):
    out = tmp_path / "spectra.parquet"
    p = ray_batch(SUBSET / "img", "-o", out, "--batch-size", "16", "--workers", "2",
                  "--threads", "1", "--backend", "cpu")
    assert p.returncode == 0, p.stderr[-4000:]
    assert "XDG_RUNTIME_DIR" not in p.stderr, p.stderr[-4000:]
    assert f"ray_batch: {len(IMAGES)} rows, 0 bad" in summary_line(p)
    assert "images/s, 2 workers x 1 threads" in summary_line(p) and str(out) in summary_line(p)
    table = pq.read_table(out)
    assert set(table.column_names) >= {"path", "label", "mu", "ood_score", "ood_outlier", "spectrum", "error"}
    rows = table.to_pylist()
    assert sorted(Path(r["path"]).name for r in rows) == sorted(p.name for p in IMAGES)
    for r in rows:
        cli = cli_infer[Path(r["path"]).name]
        assert r["error"] is None
        assert r["label"] == cli["terrain"]["label"]
        assert abs(r["mu"] - cli["friction"]) <= TOL
        assert abs(r["ood_score"] - cli["ood"]["score"]) <= TOL * max(1.0, abs(cli["ood"]["score"]))
        assert r["ood_outlier"] == cli["ood"]["outlier"]
        assert len(r["spectrum"]) == 1550
        np.testing.assert_allclose(np.asarray(r["spectrum"], np.float32), cli["spectrum"], rtol=0, atol=TOL)
    assert siblings(out) == []


@pytest.fixture(scope="module")
def bad_folder(tmp_path_factory):
    """Six good subset patches and four bad files (truncated, not an image, oversized, empty)."""
    from test_bag import bad_images

    d = tmp_path_factory.mktemp("bad") / "img"
    d.mkdir()
    for p in IMAGES[:6]:
        shutil.copy(p, d / p.name)
    (d / "notes.txt").write_text("not an input: no image extension\n")
    return d, bad_images(d)


def test_bad_files_are_error_rows_and_reruns_refuse_or_replace(cli_infer, bad_folder, tmp_path):
    d, expect = bad_folder
    out = tmp_path / "out.parquet"
    p = ray_batch(d, "-o", out, "--batch-size", "4", "--backend", "cpu")
    assert p.returncode == 1, p.stderr[-4000:]
    assert "ray_batch: 10 rows, 4 bad" in summary_line(p)
    rows = {Path(r["path"]).name: r for r in pq.read_table(out).to_pylist()}
    assert len(rows) == 10
    for name, says in expect.items():
        r = rows[name]
        assert r["error"] and str(d / name) in r["error"] and says in r["error"], r["error"]
        assert (r["label"], r["mu"], r["ood_score"], r["ood_outlier"], r["spectrum"]) == (None,) * 5
    for p_ in IMAGES[:6]:
        r, cli = rows[p_.name], cli_infer[p_.name]
        assert r["error"] is None and r["label"] == cli["terrain"]["label"]
        np.testing.assert_allclose(np.asarray(r["spectrum"], np.float32), cli["spectrum"], rtol=0, atol=TOL)
    first = sorted(f.name for f in out.iterdir())

    # the same output again: refused before any work, the first run's files untouched
    p = ray_batch(d, "-o", out, "--backend", "cpu")
    assert p.returncode == 2, p.stderr[-4000:]
    assert "exists and is not empty: pass overwrite (--overwrite)" in p.stderr
    assert sorted(f.name for f in out.iterdir()) == first

    # --fail-on-error with --overwrite: aborts at a bad file, and the old output stays whole
    p = ray_batch(d, "-o", out, "--overwrite", "--fail-on-error", "--backend", "cpu")
    assert p.returncode == 3, p.stderr[-4000:]
    assert "--fail-on-error" in summary_line(p) and "nothing written" in summary_line(p)
    assert any(str(d / n) in summary_line(p) for n in expect), summary_line(p)
    assert sorted(f.name for f in out.iterdir()) == first
    assert siblings(out) == []

    # --overwrite replaces: the same 10 rows, not 20
    p = ray_batch(d, "-o", out, "--overwrite", "--backend", "cpu")
    assert p.returncode == 1, p.stderr[-4000:]
    assert pq.read_table(out).num_rows == 10
    assert siblings(out) == []


def test_bags_split_over_workers_give_keyed_rows_and_error_rows(tmp_path):
    pytest.importorskip("mcap", reason="the mcap package is not installed (pip install mcap)")
    import rsnet
    from bagfiles import IMAGE, T0, corrupt_chunk, image_msg, picture, write_db3, write_mcap

    dt = 10_000_000
    imgs = [picture(48, 64, i) for i in range(12)]
    msgs = [("/cam", IMAGE, T0 + i * dt, image_msg((50, i), im, f"f{i}")) for i, im in enumerate(imgs)]
    mcap = tmp_path / "drive.mcap"
    write_mcap(mcap, msgs, chunk_size=64)
    corrupt_chunk(mcap, T0 + 5 * dt)
    db3 = tmp_path / "drive.db3"
    write_db3(db3, msgs[:5])
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not a bag")
    out = tmp_path / "bags.parquet"
    p = ray_batch(mcap, db3, junk, "--topic", "/cam", "-o", out, "--workers", "2", "--threads", "1",
                  "--frames-per-task", "4", "--batch-size", "3", "--backend", "cpu")
    assert p.returncode == 1, p.stderr[-4000:]
    # 12 + 5 messages, less the one lost in the corrupt chunk, plus its error row and junk's
    assert "ray_batch: 18 rows, 2 bad" in summary_line(p)
    t = pq.read_table(out)
    assert t.column_names[:6] == ["bag", "topic", "index", "log_time", "stamp", "frame_id"]
    rows = t.to_pylist()
    bad = [r for r in rows if r["error"]]
    assert sorted((Path(r["bag"]).name, r["label"] is None) for r in bad) == [("drive.mcap", True), ("junk.mcap", True)]
    assert any("messages 5..6 of the topic are lost" in r["error"] for r in bad)
    assert any("not an MCAP or sqlite3" in r["error"] for r in bad)
    good = sorted(((Path(r["bag"]).name, r["index"]), r) for r in rows if not r["error"])
    keys = [k for k, _ in good]
    assert keys == sorted([("drive.db3", i) for i in range(5)] + [("drive.mcap", i) for i in range(12) if i != 5])
    engine = rsnet.Engine(backend="cpu")
    want = engine.infer(imgs, batch_size=12)
    for (_, i), r in good:
        assert (r["topic"], r["log_time"], r["stamp"], r["frame_id"]) == ("/cam", T0 + i * dt, 50 * 10**9 + i, f"f{i}")
        assert r["label"] == want["terrain"][i]
        assert abs(r["mu"] - float(want["friction"][i])) <= TOL
        np.testing.assert_allclose(np.asarray(r["spectrum"], np.float32), want["spectrum"][i], rtol=0, atol=TOL)
    # the planned split: 12 frames in tasks of 4 (and 5 in 2), each task one time range
    import rsnet.ray as rr

    tasks = rr.bag_tasks([str(mcap), str(db3)], "/cam", workers=2, frames_per_task=4)
    assert [(Path(t["bag"]).name, t["first_index"], t["frames"]) for t in tasks] == [
        ("drive.mcap", 0, 4), ("drive.mcap", 4, 4), ("drive.mcap", 8, 4),
        ("drive.db3", 0, 2), ("drive.db3", 2, 3)]
    assert (tasks[0]["start_ns"], tasks[0]["end_ns"], tasks[1]["start_ns"], tasks[2]["end_ns"]) == (
        None, T0 + 4 * dt, T0 + 4 * dt, None)
