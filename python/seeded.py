"""Portable counter-based generator "seeded-v1", bit-identical to the Rust `src/rng.rs`.

All integer arithmetic is uint32 with wrapping (numpy uint32 arrays); all float arithmetic
is float32 with no float64 intermediates, in exactly the operation order of the Rust code.
"""
import numpy as np

_U32 = np.uint32
_MASK = 0xFFFFFFFF


def mix32(x):
    """lowbias32. Accepts a Python int (returns int) or a uint32 array (returns uint32 array)."""
    scalar = not isinstance(x, np.ndarray)
    x = np.array(x & _MASK if scalar else x, dtype=np.uint32)
    with np.errstate(over="ignore"):
        x = x ^ (x >> _U32(16))
        x = x * _U32(0x7FEB352D)
        x = x ^ (x >> _U32(15))
        x = x * _U32(0x846CA68B)
        x = x ^ (x >> _U32(16))
    return int(x) if scalar else x


def hash4(k0, k1, k2, k3):
    """Hash of a 4-word counter; any argument may be a uint32 array (broadcast)."""
    def arr(k):
        if isinstance(k, np.ndarray):
            return k.astype(np.uint32, copy=False)
        return np.uint32(int(k) & _MASK)
    scalar = not any(isinstance(k, np.ndarray) for k in (k0, k1, k2, k3))
    h = mix32(np.asarray(arr(k0) ^ _U32(0x9E3779B9), dtype=np.uint32))
    h = mix32(np.asarray(h ^ arr(k1), dtype=np.uint32))
    h = mix32(np.asarray(h ^ arr(k2), dtype=np.uint32))
    h = mix32(np.asarray(h ^ arr(k3), dtype=np.uint32))
    return int(h) if scalar else h


def unit_f32(h):
    """(h >> 8) as f32 * 2^-24: uniform in [0, 1), exact in float32."""
    h = np.asarray(h, dtype=np.uint32)
    return (h >> _U32(8)).astype(np.float32) * np.float32(1.0 / 16777216.0)


def fnv1a32(s):
    h = 0x811C9DC5
    for b in s.encode("utf-8"):
        h ^= b
        h = (h * 0x01000193) & _MASK
    return h


def uniform_stream(seed, key, n):
    """The n values u_i = unit_f32(hash4(seed, fnv1a32(key), i, 0)), i = 0..n-1 (float32)."""
    i = np.arange(n, dtype=np.uint32)
    return unit_f32(hash4(seed, fnv1a32(key), i, 0))


def seeded_value(key, shape, seed):
    """seeded-v1 value of the reference state-dict tensor `key` with PyTorch shape `shape`.

    Returns a float32 numpy array of `shape` (C order), or None for num_batches_tracked
    (which is an int64 scalar zero).
    """
    parts = key.split(".")
    leaf = parts[-1]
    parent = parts[-2] if len(parts) >= 2 else ""
    if leaf == "num_batches_tracked":
        return None
    shape = tuple(int(d) for d in shape)
    n = int(np.prod(shape, dtype=np.int64)) if shape else 1
    assert n < 2 ** 32
    u = uniform_stream(seed, key, n)
    f = np.float32
    if leaf == "running_var":
        v = f(0.5) + u
    elif leaf == "running_mean":
        v = f(0.2) * u - f(0.1)
    elif parent.startswith("norm") and leaf == "weight":
        v = f(0.5) + u
    elif parent.startswith("norm") and leaf == "bias":
        v = f(0.2) * u - f(0.1)
    elif leaf == "weight":
        fan_in = int(np.prod(shape[1:], dtype=np.int64)) if len(shape) > 1 else 1
        bound = np.sqrt(f(6) / f(fan_in))  # float32 sqrt of a float32 quotient
        assert bound.dtype == np.float32
        v = (f(2) * u - f(1)) * bound
    elif leaf == "bias":
        v = f(0.1) * u - f(0.05)
    else:
        raise ValueError(f"seeded-v1: no rule for tensor {key!r}")
    assert v.dtype == np.float32, (key, v.dtype)
    return v.reshape(shape)


def self_test():
    assert mix32(1) == 0x688990C0, hex(mix32(1))
    assert fnv1a32("a") == 0xE40C292C
    assert fnv1a32("") == 0x811C9DC5
    assert hash4(0, 0, 0, 0) != 0
    # vectorised == scalar
    i = np.arange(17, dtype=np.uint32)
    hv = hash4(7, 1, i, 0)
    assert all(int(hv[j]) == hash4(7, 1, j, 0) for j in range(17))
    u = uniform_stream(7, "x", 100000)
    assert u.dtype == np.float32 and u.min() >= 0 and u.max() < 1
    assert abs(float(u.mean()) - 0.5) < 0.01
    return True


if __name__ == "__main__":
    self_test()
    print("seeded.py self-test ok; mix32(1)=%#010x hash4(0,0,0,0)=%#010x" % (mix32(1), hash4(0, 0, 0, 0)))
