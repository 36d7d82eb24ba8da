"""rsnet.BagReader over bags written here (MCAP and .db3): the frames come back as written,
with their stamps, frame ids and whole-topic indexes, also for a time range; a corrupt chunk
is an error item and reading goes on. rsnet.read_image on bad files raises ValueError naming
the file, as `rsnet infer` reports it."""

import numpy as np
import pytest

import rsnet
from bagfiles import (COMPRESSED, IMAGE, T0, compressed_msg, corrupt_chunk, image_msg,
                      picture, png, write_db3, write_mcap)

pytest.importorskip("mcap", reason="the mcap package is not installed (pip install mcap)")

DT = 5_000_000  # 5 ms between frames


def frames_bag(n=7, h=6, w=9):
    """n frames on /cam (rgb8 and bgr8 alternating) and a second topic between them."""
    imgs = [picture(h, w, i) for i in range(n)]
    msgs = []
    for i, img in enumerate(imgs):
        t = T0 + i * DT
        msgs.append(("/cam", IMAGE, t, image_msg((100, i), img, f"cam{i}", "rgb8" if i % 2 else "bgr8")))
        msgs.append(("/other", IMAGE, t + 1, image_msg((200, i), img)))
    return imgs, msgs


@pytest.mark.parametrize("kind", ["mcap", "db3"])
def test_frames_stamps_indexes_and_time_ranges(tmp_path, kind):
    imgs, msgs = frames_bag()
    path = tmp_path / f"b.{kind}"
    (write_mcap if kind == "mcap" else write_db3)(path, msgs, **({"chunk_size": 400} if kind == "mcap" else {}))
    r = rsnet.BagReader(path, "/cam")
    assert (r.topic, r.type_name, r.message_count) == ("/cam", IMAGE, 7)
    assert r.time_range == (T0, T0 + 6 * DT)
    np.testing.assert_array_equal(r.log_times(), np.array([T0 + i * DT for i in range(7)], np.uint64))
    got = list(r)
    assert [f["index"] for f in got] == list(range(7))
    for i, f in enumerate(got):
        assert f["error"] is None
        assert f["log_time"] == T0 + i * DT
        assert f["stamp"] == 100 * 10**9 + i
        assert f["frame_id"] == f"cam{i}"
        assert f["image"].dtype == np.uint8 and f["image"].shape == (6, 9, 3)
        np.testing.assert_array_equal(f["image"], imgs[i])
    # a range [3rd, 6th): whole-topic indexes, counted from the log times or given
    part = list(r.read(T0 + 2 * DT, T0 + 5 * DT))
    assert [(f["index"], f["log_time"]) for f in part] == [(i, T0 + i * DT) for i in (2, 3, 4)]
    given = list(r.read(T0 + 2 * DT, T0 + 5 * DT, first_index=100))
    assert [f["index"] for f in given] == [100, 101, 102]
    assert list(r.read(T0 + 7 * DT)) == []
    with pytest.raises(ValueError, match="end_ns .* must be after start_ns"):
        r.read(T0 + DT, T0)


def test_compressed_frames_decode_as_the_png_they_hold(tmp_path):
    img = picture(5, 4, 9)
    path = tmp_path / "c.mcap"
    write_mcap(path, [("/c", COMPRESSED, T0, compressed_msg((1, 2), png(img)))])
    (f,) = list(rsnet.BagReader(path, "/c"))
    np.testing.assert_array_equal(f["image"], img)
    assert (f["stamp"], f["frame_id"], f["index"]) == (10**9 + 2, "camera", 0)


def test_a_corrupt_chunk_is_an_error_item_and_reading_goes_on(tmp_path):
    imgs, msgs = frames_bag(6)
    cam = [m for m in msgs if m[0] == "/cam"]
    path = tmp_path / "c.mcap"
    write_mcap(path, cam, chunk_size=64)  # about one message a chunk
    corrupt_chunk(path, T0 + 2 * DT)
    r = rsnet.BagReader(path, "/cam")
    # the chunk's message index is intact: its message is still counted
    assert len(r.log_times()) == 6
    got = list(r)
    good = [f for f in got if f["error"] is None]
    bad = [f for f in got if f["error"] is not None]
    assert [f["index"] for f in good] == [0, 1, 3, 4, 5]
    for f in good:
        np.testing.assert_array_equal(f["image"], imgs[f["index"]])
    assert len(bad) == 1 and bad[0]["image"] is None
    assert "corrupt" in bad[0]["error"] and "messages 2..3 of the topic are lost" in bad[0]["error"]
    # a range read after the corrupt chunk keeps whole-topic indexes
    assert [f["index"] for f in r.read(T0 + 3 * DT)] == [3, 4, 5]


def test_a_bad_message_is_an_error_item_naming_its_index(tmp_path):
    img = picture(4, 4, 1)
    bad = bytearray(image_msg((0, 1), img))
    bad = bytes(bad[:-10])  # the pixel data cut short
    msgs = [("/cam", IMAGE, T0, image_msg((0, 0), img)), ("/cam", IMAGE, T0 + 1, bad),
            ("/cam", IMAGE, T0 + 2, image_msg((0, 2), img))]
    path = tmp_path / "m.db3"
    write_db3(path, msgs)
    got = list(rsnet.BagReader(path, "/cam"))
    assert [f["index"] for f in got] == [0, 1, 2]
    assert got[1]["image"] is None and got[1]["log_time"] == T0 + 1
    assert "message 1" in got[1]["error"] and "truncated" in got[1]["error"], got[1]["error"]
    assert got[0]["error"] is None and got[2]["error"] is None


def test_wrong_topic_and_not_a_bag_say_what_is_wrong(tmp_path):
    _, msgs = frames_bag(2)
    path = tmp_path / "b.db3"
    write_db3(path, msgs)
    with pytest.raises(RuntimeError, match=r'no topic "/nope"; the bag has: /cam \(sensor_msgs/msg/Image\), /other'):
        rsnet.BagReader(path, "/nope")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello, not a bag")
    with pytest.raises(RuntimeError, match="not an MCAP or sqlite3"):
        rsnet.BagReader(junk, "/cam")
    with pytest.raises(FileNotFoundError):
        rsnet.BagReader(tmp_path / "missing.mcap", "/cam")


def bad_images(d):
    """A truncated PNG, a text file named .png, a PNG declaring 50000 x 50000 pixels and an
    empty file: {name: what the error must say}."""
    from conftest import IMAGES

    good = IMAGES[0].read_bytes()
    (d / "truncated.png").write_bytes(good[: len(good) // 2])
    (d / "not_an_image.png").write_bytes(b"this is a text file, not a PNG\n" * 4)
    # a valid 1x1 PNG whose IHDR then declares 50000 x 50000 (CRC fixed, so only the size is wrong)
    import struct
    import zlib

    one = bytearray(png(np.zeros((1, 1, 3), np.uint8)))
    ihdr = one.index(b"IHDR")
    one[ihdr + 4:ihdr + 12] = struct.pack(">II", 50000, 50000)
    one[ihdr + 17:ihdr + 21] = struct.pack(">I", zlib.crc32(bytes(one[ihdr:ihdr + 17])))
    (d / "oversized.png").write_bytes(bytes(one))
    (d / "empty.png").write_bytes(b"")
    return {
        "truncated.png": "cannot decode: unexpected end of file",
        # named .png: the crate reads it as one (the content says nothing) and the PNG decoder refuses it
        "not_an_image.png": "Invalid PNG signature",
        "oversized.png": "declared size 50000×50000 is over the limit",
        "empty.png": "cannot read its header: unexpected end of file",
    }


def test_read_image_refuses_bad_files_naming_them(tmp_path):
    expect = bad_images(tmp_path)
    for name, says in expect.items():
        p = tmp_path / name
        for src, kw in ((p, {}), (p.read_bytes(), {"name": str(p)})):
            with pytest.raises(ValueError) as e:
                rsnet.read_image(src, **kw)
            assert str(p) in str(e.value) and says in str(e.value), (name, str(e.value))


def test_read_image_equals_pil(subset_images):
    from conftest import IMAGES

    np.testing.assert_array_equal(rsnet.read_image(IMAGES[0]), subset_images[0])
    np.testing.assert_array_equal(rsnet.read_image(IMAGES[1].read_bytes()), subset_images[1])
