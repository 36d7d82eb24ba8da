//! ROS 2 bags: MCAP files (the `mcap` crate over a memory map) and sqlite3 `.db3` files
//! (`rusqlite`), or a bag directory holding one of them.
//!
//! Reading is streamed: an MCAP is read one chunk at a time (chunks without the requested
//! topic, or outside the time range, are never decompressed) and a `.db3` one row at a time,
//! so memory stays flat however long the bag. A chunk that fails to decompress or parse is
//! reported and skipped; reading goes on with the next. Every size a file declares is checked
//! before it is allocated ([`MAX_MESSAGE`], [`MAX_CHUNK`]).

use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// Largest message accepted (bytes): a 7680 × 4320 RGBA frame is 133 MB.
pub const MAX_MESSAGE: usize = 256 << 20;
/// Largest MCAP chunk accepted (decompressed bytes).
pub const MAX_CHUNK: u64 = 1 << 30;

/// One topic of a bag.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TopicInfo {
    /// Topic name.
    pub name: String,
    /// Message type, e.g. `sensor_msgs/msg/Image`.
    pub type_name: String,
    /// Serialization (`cdr` for ROS 2).
    pub encoding: String,
    /// Messages on the topic, when the bag says.
    pub count: Option<u64>,
}

/// A serialized message.
#[derive(Clone, Debug)]
pub struct RawMessage {
    /// Position among the topic's messages read (0 = the first at or after the range start,
    /// or the `first_index` given to [`Bag::read_indexed`]).
    pub index: u64,
    /// Receive time, ns since the epoch.
    pub log_time: u64,
    /// The CDR bytes.
    pub data: Vec<u8>,
}

/// What [`Bag::read`] hands over: a message, or a problem with part of the bag that was
/// skipped (reading goes on).
#[derive(Clone, Debug)]
pub enum BagEvent {
    /// A message on the topic.
    Message(RawMessage),
    /// Part of the bag could not be read.
    Skipped(String),
}

/// Log-time bounds, ns since the epoch: `start ≤ t < end`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TimeRange {
    /// Inclusive lower bound.
    pub start: Option<u64>,
    /// Exclusive upper bound.
    pub end: Option<u64>,
}

impl TimeRange {
    fn contains(&self, t: u64) -> bool {
        self.start.is_none_or(|s| t >= s) && self.end.is_none_or(|e| t < e)
    }
    fn overlaps(&self, first: u64, last: u64) -> bool {
        self.start.is_none_or(|s| last >= s) && self.end.is_none_or(|e| first < e)
    }
}

enum Storage {
    Mcap {
        map: memmap2::Mmap,
        summary: Option<mcap::Summary>,
    },
    Sqlite(rusqlite::Connection),
}

/// An open bag.
pub struct Bag {
    path: PathBuf,
    storage: Storage,
}

fn bag_err(path: &Path, m: impl std::fmt::Display) -> Error {
    Error::Other(format!("bag {}: {m}", path.display()))
}

impl Bag {
    /// Opens an `.mcap` or `.db3` file (by content), or a bag directory holding exactly one.
    pub fn open(path: impl AsRef<Path>) -> Result<Bag> {
        let path = path.as_ref();
        let file = if path.is_dir() {
            let mut found = Vec::new();
            for e in std::fs::read_dir(path).map_err(|e| Error::io(path, e))? {
                let p = e.map_err(|e| Error::io(path, e))?.path();
                if matches!(p.extension().and_then(|x| x.to_str()), Some("mcap" | "db3")) {
                    found.push(p);
                }
            }
            found.sort();
            match found.len() {
                1 => found.remove(0),
                0 => return Err(bag_err(path, "the directory holds no .mcap or .db3 file")),
                n => {
                    return Err(bag_err(
                        path,
                        format!("the directory holds {n} storage files (a split bag): pass one file at a time"),
                    ))
                }
            }
        } else {
            path.to_path_buf()
        };
        let f = std::fs::File::open(&file).map_err(|e| Error::io(&file, e))?;
        let mut magic = [0u8; 16];
        let n = {
            use std::io::Read;
            (&f).read(&mut magic).map_err(|e| Error::io(&file, e))?
        };
        let storage = if magic[..n].starts_with(mcap::MAGIC) {
            // SAFETY: the map is read-only; a bag being rewritten while we read it can give
            // wrong bytes, which the checked readers then report as corrupt.
            let map = unsafe { memmap2::Mmap::map(&f) }.map_err(|e| Error::io(&file, e))?;
            // Chunks are read in file order: let the kernel read ahead.
            #[cfg(unix)]
            let _ = map.advise(memmap2::Advice::Sequential);
            // Every length inside a record is checked before the crate reserves it.
            super::mcap_check::check_file(&map)
                .map_err(|e| bag_err(&file, format!("MCAP: {e}")))?;
            let summary = mcap::Summary::read(&map)
                .map_err(|e| bag_err(&file, format!("MCAP summary: {e}")))?;
            Storage::Mcap { map, summary }
        } else if magic[..n].starts_with(b"SQLite format 3\0") {
            let conn = rusqlite::Connection::open_with_flags(
                &file,
                rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY
                    | rusqlite::OpenFlags::SQLITE_OPEN_NO_MUTEX,
            )
            .map_err(|e| bag_err(&file, e))?;
            conn.set_limit(
                rusqlite::limits::Limit::SQLITE_LIMIT_LENGTH,
                MAX_MESSAGE as i32,
            )
            .map_err(|e| bag_err(&file, e))?;
            Storage::Sqlite(conn)
        } else {
            return Err(bag_err(
                &file,
                "not an MCAP or sqlite3 (.db3) bag (unrecognised content)",
            ));
        };
        Ok(Bag {
            path: file,
            storage,
        })
    }

    /// The storage file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The bag's topics, sorted by name.
    pub fn topics(&self) -> Result<Vec<TopicInfo>> {
        let mut out = match &self.storage {
            Storage::Mcap {
                summary: Some(s), ..
            } => s
                .channels
                .values()
                .map(|c| TopicInfo {
                    name: c.topic.clone(),
                    type_name: c
                        .schema
                        .as_ref()
                        .map(|s| s.name.clone())
                        .unwrap_or_default(),
                    encoding: c.message_encoding.clone(),
                    count: s
                        .stats
                        .as_ref()
                        .map(|st| st.channel_message_counts.get(&c.id).copied().unwrap_or(0)),
                })
                .collect(),
            Storage::Mcap { map, summary: None } => {
                // No summary (a bag whose writer died): one pass over the messages.
                let mut topics: std::collections::BTreeMap<u16, TopicInfo> = Default::default();
                let stream = mcap::MessageStream::new(map).map_err(|e| bag_err(&self.path, e))?;
                for m in stream {
                    let Ok(m) = m else { break };
                    let t = topics.entry(m.channel.id).or_insert_with(|| TopicInfo {
                        name: m.channel.topic.clone(),
                        type_name: m
                            .channel
                            .schema
                            .as_ref()
                            .map(|s| s.name.clone())
                            .unwrap_or_default(),
                        encoding: m.channel.message_encoding.clone(),
                        count: Some(0),
                    });
                    if let Some(c) = t.count.as_mut() {
                        *c += 1;
                    }
                }
                topics.into_values().collect()
            }
            Storage::Sqlite(conn) => {
                let q = "SELECT t.name, t.type, t.serialization_format, \
                         (SELECT COUNT(*) FROM messages m WHERE m.topic_id = t.id) FROM topics t";
                let mut st = conn
                    .prepare(q)
                    .map_err(|e| bag_err(&self.path, format!("not a ROS 2 sqlite3 bag: {e}")))?;
                let rows = st
                    .query_map([], |r| {
                        Ok(TopicInfo {
                            name: r.get(0)?,
                            type_name: r.get(1)?,
                            encoding: r.get(2)?,
                            count: Some(r.get::<_, i64>(3)?.max(0) as u64),
                        })
                    })
                    .map_err(|e| bag_err(&self.path, e))?;
                rows.collect::<rusqlite::Result<Vec<_>>>()
                    .map_err(|e| bag_err(&self.path, e))?
            }
        };
        out.sort_by(|a, b| a.name.cmp(&b.name));
        Ok(out)
    }

    /// The topic `name`, or an error listing the topics the bag has.
    pub fn topic(&self, name: &str) -> Result<TopicInfo> {
        let topics = self.topics()?;
        topics
            .iter()
            .find(|t| t.name == name)
            .cloned()
            .ok_or_else(|| {
                let list: Vec<String> = topics
                    .iter()
                    .map(|t| format!("{} ({})", t.name, t.type_name))
                    .collect();
                bag_err(
                    &self.path,
                    format!(
                        "no topic {name:?}; the bag has: {}",
                        if list.is_empty() {
                            "no topics".into()
                        } else {
                            list.join(", ")
                        }
                    ),
                )
            })
    }

    /// The earliest log time in the bag (ns), if it has messages.
    pub fn start_time(&self) -> Result<Option<u64>> {
        match &self.storage {
            Storage::Mcap {
                summary: Some(s), ..
            } if s.stats.as_ref().is_some_and(|st| st.message_count > 0) => {
                Ok(s.stats.as_ref().map(|st| st.message_start_time))
            }
            Storage::Mcap { map, .. } => Ok(mcap::MessageStream::new(map)
                .map_err(|e| bag_err(&self.path, e))?
                .filter_map(|m| m.ok())
                .map(|m| m.log_time)
                .min()),
            Storage::Sqlite(conn) => conn
                .query_row("SELECT MIN(timestamp) FROM messages", [], |r| {
                    r.get::<_, Option<i64>>(0)
                })
                .map(|t| t.map(|t| t.max(0) as u64))
                .map_err(|e| bag_err(&self.path, e)),
        }
    }

    /// The log times (ns) of every message on `topic`, ascending: what splitting a bag into
    /// time ranges of about equal message counts needs, and the count of messages before a
    /// range's start (the `first_index` of [`Bag::read_indexed`] that numbers a range's
    /// messages as the whole topic's, for a bag whose chunks do not overlap in time, as
    /// rosbag2's and rsnet's do not). An indexed MCAP is answered from its message indexes without
    /// decompressing a chunk (a chunk with no index of its own is read; one whose index is
    /// unreadable is left out, as reading loses it too); a `.db3` from its timestamp column.
    pub fn log_times(&self, topic: &str) -> Result<Vec<u64>> {
        let mut times = Vec::new();
        match &self.storage {
            Storage::Mcap {
                map,
                summary: Some(s),
            } if !s.chunk_indexes.is_empty() => {
                let Some(ch) = s.channels.values().find(|c| c.topic == topic) else {
                    return self.topic(topic).map(|_| Vec::new());
                };
                for c in &s.chunk_indexes {
                    if c.message_index_offsets.is_empty() {
                        // No index: read the chunk (checked first, as read() does).
                        if c.uncompressed_size <= MAX_CHUNK
                            && super::mcap_check::check_chunk_at(
                                map,
                                c.chunk_start_offset,
                                c.chunk_length,
                                MAX_CHUNK,
                            )
                            .is_ok()
                        {
                            if let Ok(it) = s.stream_chunk(map, c) {
                                for m in it.map_while(|m| m.ok()) {
                                    if m.channel.id == ch.id {
                                        times.push(m.log_time);
                                    }
                                }
                            }
                        }
                        release(map, c);
                        continue;
                    }
                    if !c.message_index_offsets.contains_key(&ch.id) {
                        continue;
                    }
                    if let Ok(ix) = s.read_message_indexes(map, c) {
                        if let Some((_, v)) = ix.iter().find(|(k, _)| k.id == ch.id) {
                            times.extend(v.iter().map(|e| e.log_time));
                        }
                    }
                }
            }
            Storage::Mcap { .. } => {
                self.read(topic, TimeRange::default(), |ev| {
                    if let BagEvent::Message(m) = ev {
                        times.push(m.log_time);
                    }
                    true
                })?;
            }
            Storage::Sqlite(conn) => {
                self.topic(topic)?;
                let mut st = conn
                    .prepare(
                        "SELECT m.timestamp FROM messages m JOIN topics t ON m.topic_id = t.id \
                         WHERE t.name = ?1 ORDER BY m.timestamp",
                    )
                    .map_err(|e| bag_err(&self.path, e))?;
                let rows = st
                    .query_map([topic], |r| r.get::<_, i64>(0))
                    .map_err(|e| bag_err(&self.path, e))?;
                for t in rows {
                    times.push(t.map_err(|e| bag_err(&self.path, e))?.max(0) as u64);
                }
            }
        }
        times.sort_unstable();
        Ok(times)
    }

    /// Messages on `topic` in `range`, in log-time order, to `f` (return `false` to stop).
    pub fn read(
        &self,
        topic: &str,
        range: TimeRange,
        f: impl FnMut(BagEvent) -> bool,
    ) -> Result<()> {
        self.read_indexed(topic, range, 0, f)
    }

    /// [`Bag::read`] with the first message in `range` numbered `first_index` instead of 0,
    /// in [`RawMessage::index`] and in what [`BagEvent::Skipped`] says ("messages 5..6 of the
    /// topic are lost"): with the count of the topic's messages before `range.start` (from
    /// [`Bag::log_times`]), the whole topic's numbering, so a bag read in time-range pieces
    /// (one per worker) names each message as a read of the whole bag does.
    pub fn read_indexed(
        &self,
        topic: &str,
        range: TimeRange,
        first_index: u64,
        mut f: impl FnMut(BagEvent) -> bool,
    ) -> Result<()> {
        let mut index = first_index;
        match &self.storage {
            Storage::Mcap {
                map,
                summary: Some(s),
            } if !s.chunk_indexes.is_empty() => {
                let Some(ch) = s.channels.values().find(|c| c.topic == topic) else {
                    return self.topic(topic).map(|_| ());
                };
                let mut chunks: Vec<&mcap::records::ChunkIndex> = s.chunk_indexes.iter().collect();
                chunks.sort_by_key(|c| (c.message_start_time, c.chunk_start_offset));
                for c in chunks {
                    let indexed = !c.message_index_offsets.is_empty();
                    if (indexed && !c.message_index_offsets.contains_key(&ch.id))
                        || !range.overlaps(c.message_start_time, c.message_end_time)
                    {
                        continue;
                    }
                    let whence = format!(
                        "MCAP chunk at byte {} (log times {}..={} ns)",
                        c.chunk_start_offset, c.message_start_time, c.message_end_time
                    );
                    if c.uncompressed_size > MAX_CHUNK {
                        if !f(BagEvent::Skipped(format!(
                            "{whence}: declares {} bytes, over the {MAX_CHUNK}-byte limit; skipped",
                            c.uncompressed_size
                        ))) {
                            return Ok(());
                        }
                        continue;
                    }
                    let mut messages = Vec::new();
                    // Every length inside the chunk is checked before the crate reserves it;
                    // a chunk that fails is lost like one that fails to parse.
                    let res = super::mcap_check::check_chunk_at(
                        map,
                        c.chunk_start_offset,
                        c.chunk_length,
                        MAX_CHUNK,
                    )
                    .and_then(|()| {
                        s.stream_chunk(map, c)
                            .and_then(|it| {
                                for m in it {
                                    let m = m?;
                                    if m.channel.id == ch.id && range.contains(m.log_time) {
                                        messages.push((m.log_time, m.data.into_owned()));
                                    }
                                }
                                Ok(())
                            })
                            .map_err(|e| e.to_string())
                    });
                    release(map, c);
                    if let Err(e) = res {
                        let lost = s.read_message_indexes(map, c).ok().and_then(|ix| {
                            ix.iter().find(|(k, _)| k.id == ch.id).map(|(_, v)| {
                                v.iter().filter(|e| range.contains(e.log_time)).count()
                            })
                        });
                        let what = match lost {
                            Some(n) => {
                                let first = index;
                                index += n as u64;
                                format!(
                                    "messages {first}..{} of the topic are lost",
                                    first + n as u64
                                )
                            }
                            None => "its messages are lost".into(),
                        };
                        if !f(BagEvent::Skipped(format!(
                            "{whence} is corrupt ({e}): {what}"
                        ))) {
                            return Ok(());
                        }
                        continue;
                    }
                    messages.sort_by_key(|m| m.0);
                    for (t, d) in messages {
                        if !emit(&mut index, t, d, &mut f) {
                            return Ok(());
                        }
                    }
                }
                Ok(())
            }
            Storage::Mcap { map, .. } => {
                // Without a summary the crate reads chunks front to back: check them all first.
                super::mcap_check::check_file_deep(map, MAX_CHUNK)
                    .map_err(|e| bag_err(&self.path, format!("MCAP: {e}")))?;
                let stream = mcap::MessageStream::new(map).map_err(|e| bag_err(&self.path, e))?;
                let mut seen = false;
                for m in stream {
                    match m {
                        Ok(m) if m.channel.topic == topic => {
                            seen = true;
                            if range.contains(m.log_time)
                                && !emit(&mut index, m.log_time, m.data.into_owned(), &mut f)
                            {
                                return Ok(());
                            }
                        }
                        Ok(_) => {}
                        Err(e) => {
                            f(BagEvent::Skipped(format!(
                                "unindexed MCAP is corrupt after message {index} of the topic ({e}): the rest is unreadable"
                            )));
                            return Ok(());
                        }
                    }
                }
                if !seen {
                    self.topic(topic)?;
                }
                Ok(())
            }
            Storage::Sqlite(conn) => {
                let id: i64 = conn
                    .query_row("SELECT id FROM topics WHERE name = ?1", [topic], |r| {
                        r.get(0)
                    })
                    .map_err(|_| {
                        self.topic(topic)
                            .err()
                            .unwrap_or_else(|| bag_err(&self.path, "topic lookup failed"))
                    })?;
                let lo = range
                    .start
                    .map_or(i64::MIN, |s| s.min(i64::MAX as u64) as i64);
                let hi = range
                    .end
                    .map_or(i64::MAX, |e| e.min(i64::MAX as u64) as i64);
                let mut st = conn
                    .prepare(
                        "SELECT timestamp, data FROM messages WHERE topic_id = ?1 \
                         AND timestamp >= ?2 AND timestamp < ?3 ORDER BY timestamp, id",
                    )
                    .map_err(|e| bag_err(&self.path, e))?;
                let mut rows = st.query((id, lo, hi)).map_err(|e| bag_err(&self.path, e))?;
                loop {
                    match rows.next() {
                        Ok(Some(r)) => {
                            let t: i64 = r.get(0).unwrap_or(0);
                            match r.get_ref(1).map(|v| v.as_blob().map(|b| b.to_vec())) {
                                Ok(Ok(d)) => {
                                    if !emit(&mut index, t.max(0) as u64, d, &mut f) {
                                        return Ok(());
                                    }
                                }
                                _ => {
                                    let i = index;
                                    index += 1;
                                    if !f(BagEvent::Skipped(format!(
                                        "message {i}: its data is not a blob"
                                    ))) {
                                        return Ok(());
                                    }
                                }
                            }
                        }
                        Ok(None) => return Ok(()),
                        Err(e) => {
                            // A row over the length limit or a damaged page: report and stop
                            // (sqlite cannot step past it).
                            f(BagEvent::Skipped(format!(
                                "sqlite3 read failed after message {index} of the topic ({e}): the rest is unreadable"
                            )));
                            return Ok(());
                        }
                    }
                }
            }
        }
    }
}

/// Hands one message to `f` with the next index (or reports it when over [`MAX_MESSAGE`]).
fn emit(
    index: &mut u64,
    log_time: u64,
    data: Vec<u8>,
    f: &mut dyn FnMut(BagEvent) -> bool,
) -> bool {
    let i = *index;
    *index += 1;
    if data.len() > MAX_MESSAGE {
        return f(BagEvent::Skipped(format!(
            "message {i}: {} bytes is over the {MAX_MESSAGE}-byte limit",
            data.len()
        )));
    }
    f(BagEvent::Message(RawMessage {
        index: i,
        log_time,
        data,
    }))
}

/// Drops the mapped pages of chunk `c` once its messages are copied out, so the resident set
/// stays flat over a long bag instead of growing with every page read.
fn release(map: &memmap2::Mmap, c: &mcap::records::ChunkIndex) {
    #[cfg(unix)]
    {
        // madvise wants a page-aligned start; 64 KiB is a multiple of every page size.
        let start = (c.chunk_start_offset as usize) & !0xFFFF;
        let end = ((c.chunk_start_offset + c.chunk_length) as usize).min(map.len());
        if end > start {
            // SAFETY: the map is a read-only shared file mapping and nothing borrows this range
            // any more (the chunk's messages were copied out); dropped pages are read back
            // from the unchanged file if touched again.
            let _ = unsafe {
                map.unchecked_advise_range(memmap2::UncheckedAdvice::DontNeed, start, end - start)
            };
        }
    }
}
