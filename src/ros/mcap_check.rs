//! Checks the length fields of MCAP records before the `mcap` crate parses them.
//!
//! `mcap` 0.26 parses records with binrw, which reserves every string, byte array and map at
//! the length the file claims before reading it: one corrupt length in a 40-byte schema
//! record asked for 1.9 GB and aborted the process (found by `tests/proptest_readers.rs`).
//! Each record's body is a known slice, so every length inside it must fit in what is left of
//! that slice; this module walks the record layouts of the MCAP specification (v0) and
//! refuses the first field that does not. Records of unknown opcodes are skipped, as the
//! specification says.

/// The MCAP magic at both ends of a file.
const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// A reader over one record body whose every length is checked against what is left.
struct Body<'a> {
    b: &'a [u8],
    what: &'static str,
}

impl<'a> Body<'a> {
    fn take(&mut self, n: u64, field: &str) -> Result<&'a [u8], String> {
        if n > self.b.len() as u64 {
            return Err(format!(
                "{} record: {field} claims {n} bytes but {} are left in the record",
                self.what,
                self.b.len()
            ));
        }
        let (h, t) = self.b.split_at(n as usize);
        self.b = t;
        Ok(h)
    }
    fn u16(&mut self, f: &str) -> Result<u16, String> {
        Ok(u16::from_le_bytes(self.take(2, f)?.try_into().expect("2")))
    }
    fn u32(&mut self, f: &str) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.take(4, f)?.try_into().expect("4")))
    }
    fn u64(&mut self, f: &str) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.take(8, f)?.try_into().expect("8")))
    }
    fn skip(&mut self, n: u64, f: &str) -> Result<(), String> {
        self.take(n, f).map(|_| ())
    }
    /// A u32-length-prefixed string or byte array.
    fn string(&mut self, f: &str) -> Result<&'a [u8], String> {
        let n = self.u32(f)? as u64;
        self.take(n, f)
    }
    /// A map of strings to strings (u32 byte length, then entries).
    fn string_map(&mut self, f: &str) -> Result<(), String> {
        let n = self.u32(f)? as u64;
        let mut m = Body {
            b: self.take(n, f)?,
            what: self.what,
        };
        while !m.b.is_empty() {
            m.string(f)?;
            m.string(f)?;
        }
        Ok(())
    }
    /// A u32-byte-length array or map of fixed-size entries.
    fn fixed_array(&mut self, entry: u64, f: &str) -> Result<(), String> {
        let n = self.u32(f)? as u64;
        if n % entry != 0 {
            return Err(format!(
                "{} record: {f} is {n} bytes, not a whole number of {entry}-byte entries",
                self.what
            ));
        }
        self.skip(n, f)
    }
}

/// What a chunk record holds, for [`check_chunk_records`].
pub(crate) struct ChunkBody<'a> {
    pub(crate) compression: &'a [u8],
    pub(crate) uncompressed_size: u64,
    pub(crate) records: &'a [u8],
}

/// Checks one record body of opcode `op`.
fn check_body(op: u8, b: &[u8]) -> Result<(), String> {
    let name = |op| match op {
        0x01 => "header",
        0x02 => "footer",
        0x03 => "schema",
        0x04 => "channel",
        0x05 => "message",
        0x06 => "chunk",
        0x07 => "message index",
        0x08 => "chunk index",
        0x09 => "attachment",
        0x0A => "attachment index",
        0x0B => "statistics",
        0x0C => "metadata",
        0x0D => "metadata index",
        0x0E => "summary offset",
        0x0F => "data end",
        _ => "unknown",
    };
    let mut r = Body { b, what: name(op) };
    match op {
        0x01 => {
            r.string("profile")?;
            r.string("library")?;
        }
        0x03 => {
            r.u16("id")?;
            r.string("name")?;
            r.string("encoding")?;
            r.string("data")?;
        }
        0x04 => {
            r.u16("id")?;
            r.u16("schema_id")?;
            r.string("topic")?;
            r.string("message_encoding")?;
            r.string_map("metadata")?;
        }
        0x06 => {
            chunk_body(b)?;
        }
        0x07 => {
            r.u16("channel_id")?;
            r.fixed_array(16, "records")?;
        }
        0x08 => {
            r.skip(32, "times and offsets")?;
            r.fixed_array(10, "message_index_offsets")?;
            r.u64("message_index_length")?;
            r.string("compression")?;
            r.skip(16, "sizes")?;
        }
        0x09 => {
            r.skip(16, "times")?;
            r.string("name")?;
            r.string("media_type")?;
            let n = r.u64("data")?;
            r.skip(n, "data")?;
            r.u32("crc")?;
        }
        0x0A => {
            r.skip(40, "offsets, times and size")?;
            r.string("name")?;
            r.string("media_type")?;
        }
        0x0B => {
            r.skip(8 + 2 + 4 * 4 + 16, "counts and times")?;
            r.fixed_array(10, "channel_message_counts")?;
        }
        0x0C => {
            r.string("name")?;
            r.string_map("metadata")?;
        }
        0x0D => {
            r.skip(16, "offset and length")?;
            r.string("name")?;
        }
        // Fixed layouts (footer, message, summary offset, data end) and unknown opcodes hold
        // no length the crate would trust.
        _ => {}
    }
    Ok(())
}

/// The fields of a chunk record's body, checked.
pub(crate) fn chunk_body(b: &[u8]) -> Result<ChunkBody<'_>, String> {
    let mut r = Body { b, what: "chunk" };
    r.skip(16, "message times")?;
    let uncompressed_size = r.u64("uncompressed_size")?;
    r.u32("uncompressed_crc")?;
    let compression = r.string("compression")?;
    let n = r.u64("records")?;
    let records = r.take(n, "records")?;
    Ok(ChunkBody {
        compression,
        uncompressed_size,
        records,
    })
}

/// Checks a run of records (`opcode u8, length u64, body`). A record whose length runs past
/// the end stops the walk without an error: a bag cut off while recording ends that way, and
/// the `mcap` crate reports it from its own slice bounds without allocating.
pub(crate) fn check_records(data: &[u8]) -> Result<(), String> {
    walk(data, false)
}

/// The records of one decompressed chunk: here a record that runs past the end is an error,
/// because the crate reserves a chunk record's claimed length before decompressing into it
/// (and the summary section, which the crate reads by the footer's offset, is walked the
/// same way).
fn check_chunk_inner(data: &[u8]) -> Result<(), String> {
    walk(data, true)
}

fn walk(data: &[u8], strict: bool) -> Result<(), String> {
    walk_with(data, strict, &mut |_, _| Ok(()))
}

/// Walks `data`'s records, checking each body, then giving it to `also`.
fn walk_with(
    mut data: &[u8],
    strict: bool,
    also: &mut dyn FnMut(u8, &[u8]) -> Result<(), String>,
) -> Result<(), String> {
    let mut at = 0u64;
    while data.len() >= 9 {
        let op = data[0];
        let len = u64::from_le_bytes(data[1..9].try_into().expect("8"));
        if len > (data.len() - 9) as u64 {
            if strict {
                return Err(format!(
                    "a record claims {len} bytes but {} are left (record at byte {at})",
                    data.len() - 9
                ));
            }
            return Ok(());
        }
        let body = &data[9..9 + len as usize];
        check_body(op, body)
            .and_then(|()| also(op, body))
            .map_err(|e| format!("{e} (record at byte {at})"))?;
        data = &data[9 + len as usize..];
        at += 9 + len;
    }
    Ok(())
}

/// Checks a whole MCAP file's top-level records (between the leading magic and the end).
pub(crate) fn check_file(file: &[u8]) -> Result<(), String> {
    let Some(rest) = file.strip_prefix(MAGIC) else {
        return Err("no MCAP magic at the start".into());
    };
    let rest = rest.strip_suffix(MAGIC).unwrap_or(rest);
    check_records(rest)?;
    // The crate finds the summary through the footer, whatever comes before it: walk the
    // summary section on its own (a corrupt length earlier on ends the walk above).
    let Some(body) = file.strip_suffix(MAGIC) else {
        return Ok(());
    };
    let Some(footer_at) = body.len().checked_sub(29) else {
        return Ok(());
    };
    let footer = &body[footer_at..];
    if footer[0] != 0x02 || u64::from_le_bytes(footer[1..9].try_into().expect("8")) != 20 {
        return Ok(());
    }
    let summary_start = u64::from_le_bytes(footer[9..17].try_into().expect("8"));
    if summary_start == 0 {
        return Ok(());
    }
    if summary_start < MAGIC.len() as u64 || summary_start > footer_at as u64 {
        return Err(format!(
            "footer: summary_start {summary_start} is outside the file's records"
        ));
    }
    walk(&body[summary_start as usize..footer_at], true)
        .map_err(|e| format!("summary section: {e}"))
}

/// [`check_file`], then every chunk's records too (for bags without a summary, which the
/// crate reads front to back, chunks included). Chunks over `max_chunk` bytes are refused.
pub(crate) fn check_file_deep(file: &[u8], max_chunk: u64) -> Result<(), String> {
    check_file(file)?;
    let data = file.strip_prefix(MAGIC).unwrap_or(file);
    walk_with(data, false, &mut |op, body| match op {
        0x06 => check_chunk(&chunk_body(body)?, max_chunk),
        _ => Ok(()),
    })
}

/// The chunk record at `offset` (opcode, length and body, `length` bytes in all, as a chunk
/// index gives them), checked with its records.
pub(crate) fn check_chunk_at(
    file: &[u8],
    offset: u64,
    length: u64,
    max_chunk: u64,
) -> Result<(), String> {
    let rec = offset
        .checked_add(length)
        .filter(|&end| end <= file.len() as u64 && length >= 9)
        .map(|end| &file[offset as usize..end as usize])
        .ok_or_else(|| {
            format!("chunk index points past the file (byte {offset}, {length} bytes)")
        })?;
    if rec[0] != 0x06 {
        return Err(format!(
            "chunk index points at a record of opcode {:#04x}",
            rec[0]
        ));
    }
    let len = u64::from_le_bytes(rec[1..9].try_into().expect("8"));
    if len != length - 9 {
        return Err(format!(
            "chunk record length {len} disagrees with its index ({length})"
        ));
    }
    check_chunk(&chunk_body(&rec[9..])?, max_chunk)
}

/// A chunk's declared size against `max_chunk` (the crate sizes its buffer from the chunk
/// record itself, not from the index), then its records.
fn check_chunk(c: &ChunkBody<'_>, max_chunk: u64) -> Result<(), String> {
    if c.uncompressed_size > max_chunk {
        return Err(format!(
            "a chunk declares {} bytes, over the {max_chunk}-byte limit",
            c.uncompressed_size
        ));
    }
    check_chunk_records(c)
}

/// Decompresses a chunk's records (bounded by its declared size, which the caller has
/// checked) and checks them: the records inside a chunk are parsed by the crate too.
pub(crate) fn check_chunk_records(c: &ChunkBody<'_>) -> Result<(), String> {
    let cap = usize::try_from(c.uncompressed_size).map_err(|_| "chunk too large".to_string())?;
    let inner: std::borrow::Cow<[u8]> = match c.compression {
        b"" => c.records.into(),
        b"zstd" => zstd::bulk::decompress(c.records, cap)
            .map_err(|e| format!("chunk: zstd: {e}"))?
            .into(),
        b"lz4" => {
            use std::io::Read;
            let mut out = Vec::with_capacity(cap.min(64 << 20));
            lz4::Decoder::new(c.records)
                .map_err(|e| format!("chunk: lz4: {e}"))?
                .take(cap as u64)
                .read_to_end(&mut out)
                .map_err(|e| format!("chunk: lz4: {e}"))?;
            out.into()
        }
        other => {
            return Err(format!(
                "chunk: unknown compression {}",
                crate::error::quote(&String::from_utf8_lossy(other))
            ))
        }
    };
    check_chunk_inner(&inner)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(op: u8, body: &[u8]) -> Vec<u8> {
        let mut v = vec![op];
        v.extend_from_slice(&(body.len() as u64).to_le_bytes());
        v.extend_from_slice(body);
        v
    }

    fn string(s: &[u8]) -> Vec<u8> {
        let mut v = (s.len() as u32).to_le_bytes().to_vec();
        v.extend_from_slice(s);
        v
    }

    #[test]
    fn a_schema_whose_name_claims_more_than_its_record_is_refused() {
        let mut body = 1u16.to_le_bytes().to_vec();
        body.extend(string(b"sensor_msgs/msg/Image"));
        body.extend(string(b"ros2msg"));
        body.extend(string(b"uint32 height"));
        assert!(check_records(&record(0x03, &body)).is_ok());
        // The name's length claims 1.9 GB.
        body[2..6].copy_from_slice(&1_912_602_631u32.to_le_bytes());
        let e = check_records(&record(0x03, &body)).unwrap_err();
        assert!(
            e.contains("schema record: name claims 1912602631 bytes"),
            "{e}"
        );
    }

    #[test]
    fn channel_metadata_maps_are_walked_entry_by_entry() {
        let mut map = string(b"offered_qos_profiles");
        map.extend(string(b""));
        let mut body = [1u16.to_le_bytes(), 1u16.to_le_bytes()].concat();
        body.extend(string(b"/camera"));
        body.extend(string(b"cdr"));
        body.extend((map.len() as u32).to_le_bytes());
        body.extend(&map);
        assert!(check_records(&record(0x04, &body)).is_ok());
        // An entry inside the map claiming more than the map holds.
        let at = body.len() - map.len();
        body[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(check_records(&record(0x04, &body)).is_err());
    }

    #[test]
    fn a_truncated_last_record_ends_the_walk_and_unknown_opcodes_are_skipped() {
        let mut data = record(0x80, b"anything at all");
        let cut = record(0x03, &[0u8; 40]);
        data.extend_from_slice(&cut[..20]);
        assert!(check_records(&data).is_ok());
    }

    #[test]
    fn chunk_records_are_checked_after_decompression() {
        let mut bad_schema = 1u16.to_le_bytes().to_vec();
        bad_schema.extend(u32::MAX.to_le_bytes());
        let inner = record(0x03, &bad_schema);
        for (compression, records) in [
            (&b""[..], inner.clone()),
            (b"zstd", zstd::bulk::compress(&inner, 0).unwrap()),
        ] {
            let c = ChunkBody {
                compression,
                uncompressed_size: inner.len() as u64,
                records: &records,
            };
            let e = check_chunk_records(&c).unwrap_err();
            assert!(e.contains("schema record"), "{e}");
        }
    }
}
