"""ROS 2 bags for the tests, written here: CDR `sensor_msgs/msg/Image` and `CompressedImage`
messages (the layout `tests/ros_bags.rs` writes with the crate's CdrWriter), MCAP files with the
`mcap` package (chunked, uncompressed, indexed), sqlite3 `.db3` files in rosbag2's schema, and a
chunk made corrupt as the Rust test makes it."""

import io
import sqlite3
import struct
from pathlib import Path

import numpy as np

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
T0 = 1_700_000_000_000_000_000


class Cdr:
    """Little-endian CDR (XCDR1), aligned from the end of the 4-byte encapsulation header."""

    def __init__(self):
        self.buf = bytearray(b"\x00\x01\x00\x00")

    def _align(self, n):
        while (len(self.buf) - 4) % n:
            self.buf.append(0)

    def u8(self, v):
        self.buf.append(v)

    def u32(self, v):
        self._align(4)
        self.buf += struct.pack("<I", v)

    def i32(self, v):
        self._align(4)
        self.buf += struct.pack("<i", v)

    def string(self, s):
        b = s.encode()
        self.u32(len(b) + 1)
        self.buf += b + b"\x00"

    def bytes(self, b):
        self.u32(len(b))
        self.buf += b


def image_msg(stamp, img, frame_id="camera", encoding="rgb8"):
    """A `sensor_msgs/msg/Image` of the (H, W, 3) uint8 `img` (rgb8 or bgr8)."""
    h, w, _ = img.shape
    px = img if encoding == "rgb8" else img[:, :, ::-1]
    c = Cdr()
    c.i32(stamp[0])
    c.u32(stamp[1])
    c.string(frame_id)
    c.u32(h)
    c.u32(w)
    c.string(encoding)
    c.u8(0)
    c.u32(w * 3)
    c.bytes(np.ascontiguousarray(px).tobytes())
    return bytes(c.buf)


def compressed_msg(stamp, data, fmt="png", frame_id="camera"):
    c = Cdr()
    c.i32(stamp[0])
    c.u32(stamp[1])
    c.string(frame_id)
    c.string(fmt)
    c.bytes(data)
    return bytes(c.buf)


def png(img):
    from PIL import Image

    out = io.BytesIO()
    Image.fromarray(img).save(out, format="PNG")
    return out.getvalue()


def picture(h, w, seed):
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def write_mcap(path, msgs, chunk_size=1 << 20):
    """msgs: (topic, type, log time ns, CDR bytes); uncompressed chunks of about chunk_size."""
    from mcap.writer import CompressionType, Writer

    with open(path, "wb") as f:
        w = Writer(f, chunk_size=chunk_size, compression=CompressionType.NONE)
        w.start(profile="ros2", library="rsnet tests")
        chans = {}
        for seq, (topic, ty, t, data) in enumerate(msgs):
            if topic not in chans:
                s = w.register_schema(name=ty, encoding="ros2msg", data=b"")
                chans[topic] = w.register_channel(topic=topic, message_encoding="cdr", schema_id=s)
            w.add_message(chans[topic], log_time=t, data=data, publish_time=t, sequence=seq)
        w.finish()


def write_db3(path, msgs):
    c = sqlite3.connect(path)
    c.executescript(
        "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL, "
        "serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);"
        "CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, "
        "timestamp INTEGER NOT NULL, data BLOB NOT NULL);"
    )
    ids = {}
    for topic, ty, t, data in msgs:
        if topic not in ids:
            ids[topic] = len(ids) + 1
            c.execute("INSERT INTO topics VALUES (?, ?, ?, 'cdr', '')", (ids[topic], topic, ty))
        c.execute("INSERT INTO messages(topic_id, timestamp, data) VALUES (?, ?, ?)",
                  (ids[topic], t, data))
    c.commit()
    c.close()


def corrupt_chunk(path, log_time):
    """Makes the first record length of the chunk starting at `log_time` absurd (what
    `a_corrupt_chunk_is_skipped_and_reading_goes_on` does); its message index stays intact."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    c = next(c for c in summary.chunk_indexes if c.message_start_time == log_time)
    assert c.compression == "", c.compression
    # opcode, record length, start and end times, uncompressed size and CRC, an empty
    # compression string, the records length, then the first record's opcode
    at = c.chunk_start_offset + 9 + 8 + 8 + 8 + 4 + 4 + 8 + 1
    b = bytearray(Path(path).read_bytes())
    b[at + 5] = 0x7F
    Path(path).write_bytes(bytes(b))
