"""rsnet.Engine against the CLI's JSON on data/test_subset, input forms, bad input, threads."""

import re
import threading
from pathlib import Path

import numpy as np
import pytest

import rsnet
from conftest import IMAGES, REPO

TOL = 1e-6


def assert_matches_cli(out, i, row):
    """Patch i of an infer() result equals one CLI JSON line (≤ 1e-6)."""
    np.testing.assert_allclose(out["spectrum"][i], row["spectrum"], rtol=0, atol=TOL)
    probs = row["terrain"]["probabilities"]
    np.testing.assert_allclose(
        out["terrain_probs"][i], [probs[k] for k in out["labels"]], rtol=0, atol=TOL
    )
    assert out["terrain"][i] == row["terrain"]["label"]
    assert abs(out["friction"][i] - row["friction"]) <= TOL
    # the conservative bound beside mu-hat, as the CLI reports it; never above mu-hat
    assert abs(out["friction_lo"][i] - row["friction_lo"]) <= TOL
    assert 0.0 <= out["friction_lo"][i] <= out["friction"][i]
    assert abs(out["ood_score"][i] - row["ood"]["score"]) <= TOL * max(1.0, abs(row["ood"]["score"]))
    assert bool(out["ood_outlier"][i]) == row["ood"]["outlier"]
    assert out["ood_threshold"] == pytest.approx(row["ood"]["train_p99"], rel=1e-12)
    assert out["backend"] == row["backend"]
    assert out["trained"] == row["trained"]


def test_list_of_images_matches_cli_on_the_test_subset(cpu_engine, cli_infer, subset_images):
    out = cpu_engine.infer(subset_images)
    assert out["spectrum"].shape == (len(IMAGES), 1550)
    assert out["spectrum"].dtype == np.float32
    assert out["terrain_probs"].shape == (len(IMAGES), len(out["labels"]))
    for i, p in enumerate(IMAGES):
        assert_matches_cli(out, i, cli_infer[p.name])


def test_one_image_a_uint8_batch_and_a_normalised_tensor_agree(cpu_engine, cli_infer, subset_images):
    from PIL import Image

    imgs = subset_images[:5]
    batch = np.stack(imgs)  # (5, 64, 64, 3)
    outs = [cpu_engine.infer(batch), cpu_engine.infer(list(imgs))]
    # the network input built in Python: PIL's bilinear resize (which the crate reproduces
    # bit for bit), then (x/255 - 0.5)/0.5, CHW
    s = cpu_engine.input_size
    resized = np.stack([np.asarray(Image.fromarray(im).resize((s, s), Image.BILINEAR)) for im in imgs])
    tensor = ((resized.astype(np.float32) / 255.0 - 0.5) / 0.5).transpose(0, 3, 1, 2)
    outs.append(cpu_engine.infer(np.ascontiguousarray(tensor, dtype=np.float32)))
    for i in range(5):
        one = cpu_engine.infer(imgs[i])
        assert one["spectrum"].shape == (1, 1550)
        assert_matches_cli(one, 0, cli_infer[IMAGES[i].name])
        for out in outs:
            assert_matches_cli(out, i, cli_infer[IMAGES[i].name])


def test_images_of_any_size_and_strides_are_resized_like_the_cli(cpu_engine, tmp_path):
    from conftest import run_cli
    from PIL import Image
    import json

    rng = np.random.default_rng(7)
    sizes = [(17, 90), (64, 64), (200, 31)]
    imgs = [rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for h, w in sizes]
    paths = []
    for k, im in enumerate(imgs):
        paths.append(tmp_path / f"r{k}.png")
        Image.fromarray(im).save(paths[-1])
    rows = [json.loads(l) for l in run_cli("infer", "--backend", "cpu", *paths).splitlines()]
    # a non-contiguous view (every other column of a wider image) is read by value
    wide = np.repeat(imgs[0], 2, axis=1)[:, ::2]
    assert not wide.flags["C_CONTIGUOUS"]
    out = cpu_engine.infer([wide, imgs[1], imgs[2]])
    for i, row in enumerate(rows):
        np.testing.assert_allclose(out["spectrum"][i], row["spectrum"], rtol=0, atol=TOL)
        assert out["terrain"][i] == row["terrain"]["label"]


def test_batch_size_does_not_change_results(cpu_engine, subset_images):
    a = cpu_engine.infer(subset_images[:9], batch_size=16)
    b = cpu_engine.infer(subset_images[:9], batch_size=4)
    np.testing.assert_allclose(a["spectrum"], b["spectrum"], rtol=0, atol=TOL)
    np.testing.assert_allclose(a["ood_score"], b["ood_score"], rtol=1e-6, atol=TOL)


def test_wavelengths_and_metadata(cpu_engine):
    wl = cpu_engine.wavelengths_nm
    assert wl.shape == (1550,) and wl.dtype == np.float32
    assert wl[0] == pytest.approx(427.6) and wl[-1] == pytest.approx(1061.6)
    assert np.all(np.diff(wl) > 0)
    assert cpu_engine.trained is True
    assert cpu_engine.backend == "cpu"
    assert cpu_engine.labels == ["asphalt", "grass", "sand", "soil", "tile", "slick_plate"]


def test_version_is_the_crates():
    cargo = (REPO / "bindings" / "python" / "Cargo.toml").read_text()
    root = (REPO / "Cargo.toml").read_text()
    version = re.search(r'^version = "([^"]+)"', cargo, re.M).group(1)
    assert rsnet.__version__ == version
    assert re.search(r'^version = "([^"]+)"', root, re.M).group(1) == version


@pytest.mark.parametrize(
    "images, message",
    [
        (np.zeros((64, 64, 3), np.float64), "dtype float64"),
        (np.zeros((64, 64, 4), np.uint8), "shape (H, W, 3)"),
        (np.zeros((0, 64, 3), np.uint8), "H, W >= 1"),
        ([], "empty"),
        ([np.zeros((8, 8, 3), np.uint8), np.zeros((8, 8), np.uint8)], "images[1]"),
        # the bundled default's input side is 64
        (np.zeros((2, 3, 32, 32), np.float32), "(N, 3, 64, 64)"),
        (np.full((1, 3, 64, 64), np.nan, np.float32), "is NaN"),
        ("patch.png", "a str"),
        (None, "NoneType"),
    ],
)
def test_bad_images_raise_value_error(cpu_engine, images, message):
    with pytest.raises(ValueError) as e:
        cpu_engine.infer(images)
    assert message in str(e.value)


def test_bad_engine_arguments_raise(tmp_path):
    with pytest.raises(ValueError, match="bf16 is not implemented"):
        rsnet.Engine(precision="bf16")
    with pytest.raises(ValueError, match="backend must be"):
        rsnet.Engine(backend="tpu")
    with pytest.raises(FileNotFoundError, match="missing.safetensors"):
        rsnet.Engine(weights=tmp_path / "missing.safetensors", backend="cpu")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x07" * 100)
    with pytest.raises(ValueError, match="junk.safetensors"):
        rsnet.Engine(weights=str(junk), backend="cpu")
    empty = tmp_path / "empty.pth"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match="empty"):
        rsnet.Engine(weights=empty, backend="cpu")
    with pytest.raises(ValueError, match="batch_size"):
        rsnet.Engine(backend="cpu").infer(np.zeros((8, 8, 3), np.uint8), batch_size=0)
    # a file that is there but is no file of weights is bad input, as a directory
    with pytest.raises(ValueError, match="a directory, not a regular file"):
        rsnet.Engine(weights=tmp_path, backend="cpu")


def test_unreadable_files_raise_what_open_raises(tmp_path):
    """A missing file raises FileNotFoundError, one the file system refuses to read
    PermissionError: the class Python's own open() raises for the same path, with the
    crate's message naming the file and what it should hold."""
    import os

    with pytest.raises(FileNotFoundError, match=r"weights file .*missing\.safetensors: does not exist"):
        rsnet.Engine(weights=tmp_path / "missing.safetensors", backend="cpu")
    # Unreadable: a file without read permission; as root (who reads those anyway) a
    # write-only sysfs attribute, which the kernel refuses to open for reading.
    locked = tmp_path / "locked.safetensors"
    locked.write_bytes(b"\0" * 64)
    locked.chmod(0o200)
    candidates = [locked, Path("/sys/bus/pci/rescan"), Path("/sys/bus/platform/drivers_probe")]
    for path in candidates:
        try:
            open(path, "rb").close()
        except PermissionError:
            break
        except OSError:
            continue
    else:
        pytest.skip("no file here that the file system refuses to read")
    with pytest.raises(PermissionError, match=f"{path.name}: cannot be read"):
        rsnet.Engine(weights=path, backend="cpu")


def test_weights_file_equals_bundled_default(cpu_engine, subset_images):
    e = rsnet.Engine(weights=REPO / "weights" / "rsnet-default.safetensors", backend="cpu")
    a = e.infer(subset_images[:3])
    b = cpu_engine.infer(subset_images[:3])
    np.testing.assert_array_equal(a["spectrum"], b["spectrum"])


def test_threads_calling_infer_at_once_get_their_own_results(cpu_engine, subset_images):
    """8 threads share one engine and 2 more have their own; each result equals the serial one."""
    chunks = [subset_images[i::8] for i in range(8)]
    serial = [cpu_engine.infer(c) for c in chunks]
    other = rsnet.Engine(backend="cpu")
    results, errors = {}, []
    start = threading.Barrier(10)

    def work(key, engine, images):
        try:
            start.wait()
            for _ in range(2):
                results[key] = engine.infer(images)
        except Exception as ex:  # reported below
            errors.append(ex)

    threads = [threading.Thread(target=work, args=(i, cpu_engine, chunks[i])) for i in range(8)]
    threads += [threading.Thread(target=work, args=(8 + i, other, chunks[i])) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    for key, out in results.items():
        ref = serial[key % 8]
        np.testing.assert_array_equal(out["spectrum"], ref["spectrum"])
        np.testing.assert_array_equal(out["ood_score"], ref["ood_score"])
        assert out["terrain"] == ref["terrain"]


def test_other_threads_run_while_the_network_runs(cpu_engine, subset_images):
    """The GIL is released: a Python thread makes progress during one long infer call."""
    ticks = []
    done = threading.Event()

    def count():
        while not done.is_set():
            ticks.append(1)
            done.wait(0.001)

    t = threading.Thread(target=count)
    before = len(ticks)
    t.start()
    cpu_engine.infer(subset_images * 4, batch_size=64)
    during = len(ticks)
    done.set()
    t.join()
    # with the GIL held for the whole call the counter could advance only at its edges
    assert during - before > 3


def gpu_engine():
    import os

    try:
        return rsnet.Engine(backend="gpu")
    except rsnet.GpuError as e:
        if os.environ.get("RSNET_REQUIRE_GPU") == "1":
            raise
        pytest.skip(f"no GPU adapter: {e}")


def test_gpu_matches_cpu(cpu_engine, subset_images):
    g = gpu_engine()
    assert g.backend == "gpu"
    a = g.infer(subset_images[:4])
    b = cpu_engine.infer(subset_images[:4])
    assert a["backend"] == "gpu"
    scale = np.abs(b["spectrum"]).max()
    np.testing.assert_allclose(a["spectrum"], b["spectrum"], rtol=0, atol=1e-3 * scale)
    assert a["terrain"] == b["terrain"]


def test_no_usable_adapter_is_a_gpu_error():
    """With wgpu limited to a backend this machine lacks, backend="gpu" raises rsnet.GpuError."""
    import os
    import subprocess
    import sys

    code = (
        "import numpy as np, rsnet\n"
        "for make in (lambda: rsnet.Engine(backend='gpu'),\n"
        "             lambda: rsnet.Planner(np.zeros((4, 4), np.uint8), 0.1, (0, 0), backend='gpu')):\n"
        "    try:\n"
        "        make()\n"
        "        print('no error')\n"
        "    except rsnet.GpuError as e:\n"
        "        print('GpuError:', e)\n"
        "assert issubclass(rsnet.GpuError, RuntimeError)\n"
        "print('auto:', rsnet.Engine(backend='auto').backend)\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env=dict(os.environ, WGPU_BACKEND="metal" if sys.platform != "darwin" else "dx12"))
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert lines[0].startswith("GpuError: GPU:"), p.stdout
    assert lines[1].startswith("GpuError: GPU:"), p.stdout
    assert lines[2] == "auto: cpu"
