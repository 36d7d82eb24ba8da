//! `rsnet.BagReader`: the image frames of one topic of a ROS 2 bag (MCAP or sqlite3 `.db3`),
//! read by the crate's own reader (`rsnet::ros::bag`, what `rsnet infer --bag` reads) and
//! decoded by its image-message decoder, as numpy arrays. A message or part of the bag that
//! cannot be read is an item with an `error` (reading goes on), as the CLI reports and skips
//! it. This file only opens, converts and hands over; the reading is the library's.

use crate::errors::{to_py, value_error};
use numpy::ndarray::Array3;
use numpy::{IntoPyArray, PyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rsnet::ros::bag::{Bag, BagEvent, TimeRange, TopicInfo};
use rsnet::ros::image_msg::{Header, ImageKind};
use rsnet::ros::{FrameOptions, FrameSource};
use std::path::PathBuf;
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Mutex;

/// Items decoded ahead of the consumer (bounded: memory stays flat however long the bag).
const QUEUE: usize = 8;

/// The frames of one image topic of a ROS 2 bag, read by the crate.
///
/// BagReader(path, topic)
///
/// path: an .mcap or .db3 file, or a bag directory holding one.
/// topic: a sensor_msgs/msg/Image or sensor_msgs/msg/CompressedImage topic (CDR); the error
///     lists the bag's topics when it has no such topic.
///
/// Iterating (or `read(start_ns, end_ns)`) gives one dict per message, in log-time order:
/// "image" (H, W, 3) uint8, "index" (the message's position in the topic), "log_time"
/// (receive time, ns since the epoch), "stamp" (the header stamp in ns), "frame_id", and
/// "error" None; or, for a message or chunk that could not be read, "image" None and
/// "error" saying what and why. Reading runs on a thread of its own with the GIL released.
#[pyclass(name = "BagReader", module = "rsnet", frozen)]
pub struct PyBagReader {
    path: PathBuf,
    topic: TopicInfo,
    kind: ImageKind,
}

/// One message read, before it becomes a Python dict.
enum Item {
    Frame {
        index: u64,
        log_time: u64,
        header: Header,
        image: rsnet::preprocess::Rgb8,
    },
    Bad {
        index: Option<u64>,
        log_time: Option<u64>,
        error: String,
    },
    Failed(rsnet::Error),
}

impl PyBagReader {
    fn open(&self, py: Python<'_>) -> PyResult<Bag> {
        py.detach(|| Bag::open(&self.path)).map_err(to_py)
    }

    /// The bag (handed back: it is `Send` but not `Sync`) and the topic's log times, with
    /// the GIL released.
    fn times(&self, py: Python<'_>, bag: Bag) -> PyResult<(Bag, Vec<u64>)> {
        let topic = self.topic.name.as_str();
        let (bag, t) = py.detach(move || {
            let t = bag.log_times(topic);
            (bag, t)
        });
        Ok((bag, t.map_err(to_py)?))
    }
}

fn range(start_ns: Option<u64>, end_ns: Option<u64>) -> PyResult<TimeRange> {
    if let (Some(s), Some(e)) = (start_ns, end_ns) {
        if e <= s {
            return Err(value_error(format!(
                "end_ns {e} must be after start_ns {s}"
            )));
        }
    }
    Ok(TimeRange {
        start: start_ns,
        end: end_ns,
    })
}

#[pymethods]
impl PyBagReader {
    #[new]
    fn new(py: Python<'_>, path: PathBuf, topic: &str) -> PyResult<Self> {
        // FrameSource checks the topic (exists, an image type, CDR) with the CLI's messages.
        let src = py
            .detach(|| FrameSource::new(Bag::open(&path)?, topic, &FrameOptions::default()))
            .map_err(to_py)?;
        let info = src.topic().clone();
        let kind = ImageKind::of_type(&info.type_name).expect("FrameSource checked the type");
        Ok(PyBagReader {
            path: src.bag().path().to_path_buf(),
            topic: info,
            kind,
        })
    }

    /// The storage file read (the .mcap or .db3 inside a bag directory).
    #[getter]
    fn path(&self) -> String {
        self.path.to_string_lossy().into_owned()
    }

    /// The topic name.
    #[getter]
    fn topic(&self) -> &str {
        &self.topic.name
    }

    /// The message type, e.g. "sensor_msgs/msg/Image".
    #[getter]
    fn type_name(&self) -> &str {
        &self.topic.type_name
    }

    /// Messages on the topic, when the bag says (None for an MCAP without statistics).
    #[getter]
    fn message_count(&self) -> Option<u64> {
        self.topic.count
    }

    /// The log times (ns, uint64) of every message on the topic, ascending, without
    /// decoding a frame (an MCAP's message indexes, a .db3's timestamp column). The count
    /// of times before a range's start is the `index` its first message has.
    fn log_times<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<u64>>> {
        let (_, t) = self.times(py, self.open(py)?)?;
        Ok(PyArray1::from_vec(py, t))
    }

    /// (first, last) log time of the topic's messages in ns, or None when it has none.
    #[getter]
    fn time_range(&self, py: Python<'_>) -> PyResult<Option<(u64, u64)>> {
        let (_, t) = self.times(py, self.open(py)?)?;
        Ok(t.first().zip(t.last()).map(|(a, b)| (*a, *b)))
    }

    /// The messages logged in start_ns <= t < end_ns (None: unbounded), as an iterator of
    /// dicts (see the class). first_index: the index of the first message in the range (the
    /// count of the topic's messages before start_ns); None counts them from log_times()
    /// when start_ns is given, so indexes are the whole topic's.
    #[pyo3(signature = (start_ns=None, end_ns=None, first_index=None))]
    fn read(
        &self,
        py: Python<'_>,
        start_ns: Option<u64>,
        end_ns: Option<u64>,
        first_index: Option<u64>,
    ) -> PyResult<BagFrames> {
        let range = range(start_ns, end_ns)?;
        let mut bag = self.open(py)?;
        let offset = match (first_index, start_ns) {
            (Some(i), _) => i,
            (None, None) => 0,
            (None, Some(s)) => {
                let (b, t) = self.times(py, bag)?;
                bag = b;
                t.partition_point(|&t| t < s) as u64
            }
        };
        let (tx, rx) = sync_channel::<Item>(QUEUE);
        let (topic, kind) = (self.topic.name.clone(), self.kind);
        std::thread::Builder::new()
            .name("rsnet-bag-reader".into())
            .spawn(move || {
                let res = bag.read_indexed(&topic, range, offset, |ev| {
                    let item = match ev {
                        BagEvent::Message(m) => match kind.decode(&m.data) {
                            Ok(f) => Item::Frame {
                                index: m.index,
                                log_time: m.log_time,
                                header: f.header,
                                image: f.image,
                            },
                            Err(e) => Item::Bad {
                                index: Some(m.index),
                                log_time: Some(m.log_time),
                                error: format!(
                                    "{topic} message {} (log time {} ns): {e}",
                                    m.index, m.log_time
                                ),
                            },
                        },
                        BagEvent::Skipped(e) => Item::Bad {
                            index: None,
                            log_time: None,
                            error: format!("{topic}: {e}"),
                        },
                    };
                    // A dropped iterator closes the channel: stop reading.
                    tx.send(item).is_ok()
                });
                if let Err(e) = res {
                    let _ = tx.send(Item::Failed(e));
                }
            })
            .map_err(|e| {
                pyo3::exceptions::PyRuntimeError::new_err(format!(
                    "cannot start the bag reader thread: {e}"
                ))
            })?;
        Ok(BagFrames {
            rx: Mutex::new(Some(rx)),
        })
    }

    fn __iter__(&self, py: Python<'_>) -> PyResult<BagFrames> {
        self.read(py, None, None, None)
    }

    fn __repr__(&self) -> String {
        format!(
            "BagReader({:?}, {:?}, type {:?}, {} messages)",
            self.path.display().to_string(),
            self.topic.name,
            self.topic.type_name,
            self.topic
                .count
                .map_or_else(|| "?".to_string(), |c| c.to_string())
        )
    }
}

/// The frames of a `BagReader.read`, one dict each (see `BagReader`).
#[pyclass(name = "BagFrames", module = "rsnet", frozen)]
pub struct BagFrames {
    rx: Mutex<Option<Receiver<Item>>>,
}

#[pymethods]
impl BagFrames {
    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __next__<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let item = py.detach(|| {
            let mut rx = self.rx.lock().unwrap_or_else(|p| p.into_inner());
            let item = rx.as_ref().and_then(|r| r.recv().ok());
            if item.is_none() {
                *rx = None; // the reader has finished: later calls end at once
            }
            item
        });
        let Some(item) = item else { return Ok(None) };
        let d = PyDict::new(py);
        match item {
            Item::Frame {
                index,
                log_time,
                header,
                image,
            } => {
                let (w, h) = (image.width, image.height);
                let pixels =
                    Array3::from_shape_vec((h, w, 3), image.data).expect("H × W × 3 bytes");
                d.set_item("image", pixels.into_pyarray(py))?;
                d.set_item("index", index)?;
                d.set_item("log_time", log_time)?;
                let stamp =
                    i64::from(header.stamp.sec) * 1_000_000_000 + i64::from(header.stamp.nanosec);
                d.set_item("stamp", stamp)?;
                d.set_item("frame_id", header.frame_id)?;
                d.set_item("error", py.None())?;
            }
            Item::Bad {
                index,
                log_time,
                error,
            } => {
                d.set_item("image", py.None())?;
                d.set_item("index", index)?;
                d.set_item("log_time", log_time)?;
                d.set_item("stamp", py.None())?;
                d.set_item("frame_id", py.None())?;
                d.set_item("error", error)?;
            }
            Item::Failed(e) => {
                *self.rx.lock().unwrap_or_else(|p| p.into_inner()) = None;
                return Err(to_py(e));
            }
        }
        Ok(Some(d))
    }
}
