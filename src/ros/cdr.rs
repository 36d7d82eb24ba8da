//! A small checked reader and writer of ROS 2's CDR (XCDR1 plain, the `rmw` serialization):
//! a 4-byte encapsulation header (`00 01` little-endian, `00 00` big-endian), then fields
//! aligned to their size relative to the end of the header; strings are a u32 length that
//! counts a trailing NUL, sequences a u32 count.
//!
//! Every length is checked against the bytes left before anything is allocated, so a message
//! can never make the reader allocate more than its own size; strings have a further cap
//! ([`MAX_STRING`]).

/// Longest string field accepted (encodings, frame ids, formats are short).
pub const MAX_STRING: usize = 4096;

/// A CDR decoding failure: what was being read and at which byte.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CdrError(pub String);

impl std::fmt::Display for CdrError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// Reads fields in order from one serialized message.
pub struct CdrReader<'a> {
    body: &'a [u8],
    pos: usize,
    little: bool,
}

type R<T> = std::result::Result<T, CdrError>;

impl<'a> CdrReader<'a> {
    /// Checks the encapsulation header.
    pub fn new(msg: &'a [u8]) -> R<Self> {
        if msg.len() < 4 {
            return Err(CdrError(format!(
                "truncated: {} bytes, no CDR header",
                msg.len()
            )));
        }
        let little = match (msg[0], msg[1]) {
            (0, 1) => true,
            (0, 0) => false,
            (a, b) => {
                return Err(CdrError(format!(
                    "unsupported CDR encapsulation {a:#04x} {b:#04x} (expected plain CDR)"
                )))
            }
        };
        Ok(CdrReader {
            body: &msg[4..],
            pos: 0,
            little,
        })
    }

    fn take(&mut self, n: usize, what: &str) -> R<&'a [u8]> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.body.len());
        match end {
            Some(e) => {
                let s = &self.body[self.pos..e];
                self.pos = e;
                Ok(s)
            }
            None => Err(CdrError(format!(
                "truncated: {what} needs {n} bytes at byte {}, {} left",
                self.pos + 4,
                self.body.len().saturating_sub(self.pos)
            ))),
        }
    }

    fn align(&mut self, n: usize, what: &str) -> R<()> {
        let pad = (n - self.pos % n) % n;
        self.take(pad, what).map(|_| ())
    }

    /// A u8.
    pub fn u8(&mut self, what: &str) -> R<u8> {
        Ok(self.take(1, what)?[0])
    }

    /// A u32.
    pub fn u32(&mut self, what: &str) -> R<u32> {
        self.align(4, what)?;
        let b: [u8; 4] = self.take(4, what)?.try_into().expect("4 bytes");
        Ok(if self.little {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    }

    /// An i32.
    pub fn i32(&mut self, what: &str) -> R<i32> {
        self.u32(what).map(|v| v as i32)
    }

    /// An f32.
    pub fn f32(&mut self, what: &str) -> R<f32> {
        self.u32(what).map(f32::from_bits)
    }

    /// An f64.
    pub fn f64(&mut self, what: &str) -> R<f64> {
        self.align(8, what)?;
        let b: [u8; 8] = self.take(8, what)?.try_into().expect("8 bytes");
        Ok(if self.little {
            f64::from_le_bytes(b)
        } else {
            f64::from_be_bytes(b)
        })
    }

    /// A string (UTF-8, at most [`MAX_STRING`] bytes).
    pub fn string(&mut self, what: &str) -> R<String> {
        let n = self.u32(what)? as usize;
        if n > MAX_STRING {
            return Err(CdrError(format!(
                "{what}: string of {n} bytes is over the {MAX_STRING}-byte limit"
            )));
        }
        let b = self.take(n, what)?;
        // The length counts the NUL terminator; tolerate writers that omit it.
        let b = b.strip_suffix(&[0]).unwrap_or(b);
        String::from_utf8(b.to_vec()).map_err(|_| CdrError(format!("{what}: not UTF-8")))
    }

    /// A `uint8[]` (borrowed from the message).
    pub fn bytes(&mut self, what: &str) -> R<&'a [u8]> {
        let n = self.u32(what)? as usize;
        self.take(n, what)
    }

    /// A `float64[]` with at most `max` entries.
    pub fn f64_seq(&mut self, what: &str, max: usize) -> R<Vec<f64>> {
        let n = self.u32(what)? as usize;
        if n > max || n.saturating_mul(8) > self.body.len() - self.pos.min(self.body.len()) {
            return Err(CdrError(format!(
                "{what}: {n} entries (at most {max}, and what the message holds)"
            )));
        }
        (0..n).map(|_| self.f64(what)).collect()
    }
}

/// Writes fields in order (little-endian CDR), the inverse of [`CdrReader`].
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    /// An empty little-endian message (header written).
    pub fn new() -> Self {
        CdrWriter {
            buf: vec![0, 1, 0, 0],
        }
    }
    fn align(&mut self, n: usize) {
        while !(self.buf.len() - 4).is_multiple_of(n) {
            self.buf.push(0);
        }
    }
    /// A u8.
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    /// A u32.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// An i32.
    pub fn i32(&mut self, v: i32) {
        self.u32(v as u32);
    }
    /// An f32.
    pub fn f32(&mut self, v: f32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// An f64.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// A string (NUL-terminated, length counting the NUL).
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }
    /// A `uint8[]` / `int8[]`.
    pub fn bytes(&mut self, b: &[u8]) {
        self.u32(b.len() as u32);
        self.buf.extend_from_slice(b);
    }
    /// The serialized message.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_alignment_and_bounds() {
        let mut w = CdrWriter::new();
        w.u8(7);
        w.u32(0xdead_beef); // aligned to 4: 3 pad bytes
        w.string("ab");
        w.f64(1.5); // aligned to 8
        w.bytes(&[1, 2, 3]);
        let m = w.finish();
        assert_eq!(m.len(), 4 + 1 + 3 + 4 + 4 + 3 + 1 + 8 + 4 + 3);
        let mut r = CdrReader::new(&m).unwrap();
        assert_eq!(r.u8("a").unwrap(), 7);
        assert_eq!(r.u32("b").unwrap(), 0xdead_beef);
        assert_eq!(r.string("c").unwrap(), "ab");
        assert_eq!(r.f64("d").unwrap(), 1.5);
        assert_eq!(r.bytes("e").unwrap(), &[1, 2, 3]);
        assert!(r.u8("f").unwrap_err().0.contains("truncated"));
        // A hostile length is refused, not allocated.
        let mut w = CdrWriter::new();
        w.u32(u32::MAX);
        let m = w.finish();
        assert!(CdrReader::new(&m)
            .unwrap()
            .bytes("data")
            .unwrap_err()
            .0
            .contains("truncated"));
        assert!(CdrReader::new(&m)
            .unwrap()
            .string("s")
            .unwrap_err()
            .0
            .contains("limit"));
        assert!(CdrReader::new(&m).unwrap().f64_seq("d", 1 << 20).is_err());
        // Big-endian header.
        let be = [0u8, 0, 0, 0, 0, 0, 0, 5];
        assert_eq!(CdrReader::new(&be).unwrap().u32("x").unwrap(), 5);
        assert!(CdrReader::new(&[0, 7, 0, 0]).is_err());
    }
}
