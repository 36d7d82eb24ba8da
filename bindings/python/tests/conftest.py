"""Shared fixtures: the repository's test subset and the `rsnet` CLI, whose outputs the
bindings must reproduce."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[3]
SUBSET = REPO / "data" / "test_subset"
IMAGES = sorted((SUBSET / "img").glob("*.png"))


def rsnet_bin() -> Path:
    """The CLI binary: $RSNET_BIN, else target/release/rsnet ($CARGO_TARGET_DIR honoured)."""
    if "RSNET_BIN" in os.environ:
        return Path(os.environ["RSNET_BIN"])
    target = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    return target / "release" / "rsnet"


def run_cli(*args, cwd=REPO) -> str:
    exe = rsnet_bin()
    if not exe.is_file():
        pytest.fail(
            f"the rsnet CLI is not at {exe}: build it with `cargo build --release` "
            "(or set RSNET_BIN); these tests compare the bindings against it"
        )
    p = subprocess.run(
        [str(exe), *map(str, args)], cwd=cwd, capture_output=True, text=True
    )
    if p.returncode != 0:
        pytest.fail(f"rsnet {' '.join(map(str, args))} failed:\n{p.stderr}")
    return p.stdout


def read_rgb(path: Path) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"), dtype=np.uint8)


@pytest.fixture(scope="session")
def cli_infer():
    """`rsnet infer --backend cpu` on every test-subset image: {file name: JSON object}."""
    out = run_cli("infer", "--backend", "cpu", *IMAGES)
    rows = [json.loads(line) for line in out.splitlines() if line.strip()]
    assert len(rows) == len(IMAGES)
    return {Path(r["image"]).name: r for r in rows}


@pytest.fixture(scope="session")
def cpu_engine():
    import rsnet

    return rsnet.Engine(backend="cpu")


@pytest.fixture(scope="session")
def subset_images():
    return [read_rgb(p) for p in IMAGES]
