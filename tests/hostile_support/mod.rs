//! Builders of hostile inputs (pickles, zip archives) and a runner for the CLI under an
//! address-space limit that reports the child's peak memory. Shared by `tests/hostile_*.rs`
//! and `tests/proptest_*.rs` (`#[path]`-included, so it is not a test target itself).
#![allow(dead_code)]

use std::ffi::OsStr;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Address space the CLI gets in the memory tests: enough for the engine on small inputs,
/// far less than any of the amplifications would need.
pub const AS_LIMIT: u64 = 1 << 30;
/// Peak resident memory a refused hostile input may cost the CLI.
pub const PEAK_LIMIT_KIB: i64 = 256 * 1024;

/// How a child run ended.
#[derive(Debug)]
pub struct Outcome {
    /// Exit code, when it exited.
    pub code: Option<i32>,
    /// The signal that killed it, when one did.
    pub signal: Option<i32>,
    pub stdout: String,
    pub stderr: String,
    /// Peak resident set of the child (KiB), from `wait4`'s rusage. An upper bound: Linux
    /// counts the forked test process's pages before `exec` too.
    pub peak_kib: i64,
}

impl Outcome {
    /// Asserts a usage error: exit 2 (clap's), no signal, no panic, every one of `needles`
    /// on stderr. Returns stderr.
    pub fn usage_error(&self, needles: &[&str]) -> &str {
        assert_eq!(
            (self.code, self.signal),
            (Some(2), None),
            "expected exit 2; stderr: {}",
            self.stderr
        );
        assert!(!self.stderr.contains("panicked"), "{}", self.stderr);
        for n in needles {
            assert!(self.stderr.contains(n), "{n:?} not in: {}", self.stderr);
        }
        &self.stderr
    }

    /// Asserts a clean refusal: exit 1, no signal, no panic, `rsnet: error:` with every one
    /// of `needles`, and a peak memory under [`PEAK_LIMIT_KIB`]. Returns stderr.
    pub fn refused(&self, needles: &[&str]) -> &str {
        if std::env::var_os("HOSTILE_VERBOSE").is_some() {
            eprintln!("[{} KiB] {}", self.peak_kib, self.stderr.trim_end());
        }
        assert_eq!(
            (self.code, self.signal),
            (Some(1), None),
            "expected exit 1; stderr: {}",
            self.stderr
        );
        assert!(!self.stderr.contains("panicked"), "{}", self.stderr);
        assert!(self.stderr.contains("rsnet: error: "), "{}", self.stderr);
        for n in needles {
            assert!(
                self.stderr.contains(n),
                "stderr lacks {n:?}: {}",
                self.stderr
            );
        }
        assert!(
            self.peak_kib < PEAK_LIMIT_KIB,
            "peak RSS {} KiB over {PEAK_LIMIT_KIB} KiB; stderr: {}",
            self.peak_kib,
            self.stderr
        );
        &self.stderr
    }
}

/// Runs the `rsnet` binary with `args` under an address-space limit of `as_limit` bytes
/// (setrlimit in the child before exec), killing it after `timeout_s` seconds.
pub fn run_capped<S: AsRef<OsStr>>(args: &[S], as_limit: u64, timeout_s: u64) -> Outcome {
    use std::os::unix::process::CommandExt;
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_rsnet"));
    cmd.args(args)
        // glibc reserves 64 MiB of address space per malloc arena and thread: keep it small
        // so the limit measures the program, not the allocator's reservations.
        .env("MALLOC_ARENA_MAX", "2")
        .env("RAYON_NUM_THREADS", "2")
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    unsafe {
        cmd.pre_exec(move || {
            let lim = libc::rlimit {
                rlim_cur: as_limit as libc::rlim_t,
                rlim_max: as_limit as libc::rlim_t,
            };
            if libc::setrlimit(libc::RLIMIT_AS, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let mut child = cmd.spawn().expect("spawn rsnet");
    let pid = child.id() as libc::pid_t;
    let mut out = child.stdout.take().unwrap();
    let mut err = child.stderr.take().unwrap();
    let t_out = std::thread::spawn(move || {
        let mut s = Vec::new();
        let _ = out.read_to_end(&mut s);
        s
    });
    let t_err = std::thread::spawn(move || {
        let mut s = Vec::new();
        let _ = err.read_to_end(&mut s);
        s
    });
    let done = Arc::new(AtomicBool::new(false));
    let watchdog = {
        let done = done.clone();
        std::thread::spawn(move || {
            for _ in 0..timeout_s * 10 {
                if done.load(Ordering::SeqCst) {
                    return false;
                }
                std::thread::sleep(std::time::Duration::from_millis(100));
            }
            if !done.load(Ordering::SeqCst) {
                unsafe { libc::kill(pid, libc::SIGKILL) };
                return true;
            }
            false
        })
    };
    let mut status: libc::c_int = 0;
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    let r = unsafe { libc::wait4(pid, &mut status, 0, &mut ru) };
    done.store(true, Ordering::SeqCst);
    assert_eq!(r, pid, "wait4 failed");
    let killed = watchdog.join().unwrap();
    assert!(
        !killed,
        "rsnet {:?} ran past {timeout_s} s and was killed",
        args.iter()
            .map(|a| a.as_ref().to_string_lossy().into_owned())
            .collect::<Vec<_>>()
    );
    // The Child is never waited through std: wait4 reaped it.
    std::mem::forget(child);
    let (code, signal) = if libc::WIFEXITED(status) {
        (Some(libc::WEXITSTATUS(status)), None)
    } else if libc::WIFSIGNALED(status) {
        (None, Some(libc::WTERMSIG(status)))
    } else {
        (None, None)
    };
    Outcome {
        code,
        signal,
        stdout: String::from_utf8_lossy(&t_out.join().unwrap()).into_owned(),
        stderr: String::from_utf8_lossy(&t_err.join().unwrap()).into_owned(),
        peak_kib: ru.ru_maxrss,
    }
}

/// A file under tests/data.
pub fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// The real torch.save checkpoint of the test data, unzipped from its gzip.
pub fn tiny_checkpoint() -> Vec<u8> {
    let gz = std::fs::read(data("tiny_checkpoint.pth.gz")).unwrap();
    let mut out = Vec::new();
    flate2::read::GzDecoder::new(&gz[..])
        .read_to_end(&mut out)
        .unwrap();
    out
}

// ---------------------------------------------------------------------------------------
// Zip archives, written by hand so the tests control every declared size.

/// One zip entry: its name, the bytes as stored, the compression method (0 stored, 8
/// deflate), and the CRC and uncompressed size the headers declare.
pub struct Entry {
    pub name: String,
    pub stored: Vec<u8>,
    pub method: u16,
    pub crc: u32,
    pub declared: u32,
}

impl Entry {
    /// An uncompressed entry with honest headers.
    pub fn stored(name: &str, data: &[u8]) -> Entry {
        Entry {
            name: name.into(),
            stored: data.to_vec(),
            method: 0,
            crc: crc32(data),
            declared: data.len() as u32,
        }
    }
}

/// The CRC-32 of zip (IEEE, reflected).
pub fn crc32(data: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in data {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xedb8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// A zip archive of `entries` (no zip64, no data descriptors).
pub fn zip(entries: &[Entry]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut central = Vec::new();
    for e in entries {
        let offset = out.len() as u32;
        let name = e.name.as_bytes();
        let mut common = Vec::new();
        common.extend(20u16.to_le_bytes()); // version needed
        common.extend(0u16.to_le_bytes()); // flags
        common.extend(e.method.to_le_bytes());
        common.extend(0u16.to_le_bytes()); // time
        common.extend(0x21u16.to_le_bytes()); // date
        common.extend(e.crc.to_le_bytes());
        common.extend((e.stored.len() as u32).to_le_bytes());
        common.extend(e.declared.to_le_bytes());
        common.extend((name.len() as u16).to_le_bytes());
        common.extend(0u16.to_le_bytes()); // extra length
        out.extend(b"PK\x03\x04");
        out.extend(&common);
        out.extend(name);
        out.extend(&e.stored);
        central.extend(b"PK\x01\x02");
        central.extend(20u16.to_le_bytes()); // version made by
        central.extend(&common);
        central.extend(0u16.to_le_bytes()); // comment length
        central.extend(0u16.to_le_bytes()); // disk
        central.extend(0u16.to_le_bytes()); // internal attributes
        central.extend(0u32.to_le_bytes()); // external attributes
        central.extend(offset.to_le_bytes());
        central.extend(name);
    }
    let cd_offset = out.len() as u32;
    out.extend(&central);
    out.extend(b"PK\x05\x06");
    out.extend(0u16.to_le_bytes());
    out.extend(0u16.to_le_bytes());
    out.extend((entries.len() as u16).to_le_bytes());
    out.extend((entries.len() as u16).to_le_bytes());
    out.extend((central.len() as u32).to_le_bytes());
    out.extend(cd_offset.to_le_bytes());
    out.extend(0u16.to_le_bytes());
    out
}

/// A torch.save-style archive: `archive/data.pkl`, `archive/byteorder` and the storages.
pub fn torch_zip(pickle: &[u8], storages: &[(&str, &[u8])]) -> Vec<u8> {
    let mut entries = vec![
        Entry::stored("archive/data.pkl", pickle),
        Entry::stored("archive/byteorder", b"little"),
    ];
    for (k, d) in storages {
        entries.push(Entry::stored(&format!("archive/data/{k}"), d));
    }
    zip(&entries)
}

/// The entries of a zip archive (names and contents), read with the `zip` crate.
pub fn unzip(bytes: &[u8]) -> Vec<(String, Vec<u8>)> {
    let mut z = zip::ZipArchive::new(std::io::Cursor::new(bytes)).unwrap();
    (0..z.len())
        .map(|i| {
            let mut f = z.by_index(i).unwrap();
            let mut d = Vec::new();
            f.read_to_end(&mut d).unwrap();
            (f.name().to_string(), d)
        })
        .collect()
}

// ---------------------------------------------------------------------------------------
// Pickles (protocol 2), op by op.

/// A pickle under construction.
#[derive(Default, Clone)]
pub struct Pickle(pub Vec<u8>);

impl Pickle {
    /// `PROTO 2`.
    pub fn new() -> Pickle {
        Pickle(b"\x80\x02".to_vec())
    }
    pub fn raw(mut self, b: &[u8]) -> Self {
        self.0.extend_from_slice(b);
        self
    }
    /// BINUNICODE.
    pub fn str(mut self, s: &str) -> Self {
        self.0.push(b'X');
        self.0.extend((s.len() as u32).to_le_bytes());
        self.0.extend(s.as_bytes());
        self
    }
    /// LONG1 with 8 bytes (any i64).
    pub fn int(mut self, v: i64) -> Self {
        self.0.extend([0x8a, 8]);
        self.0.extend(v.to_le_bytes());
        self
    }
    /// GLOBAL `module\nname\n`.
    pub fn global(mut self, module: &str, name: &str) -> Self {
        self.0.push(b'c');
        self.0.extend(format!("{module}\n{name}\n").as_bytes());
        self
    }
    /// A tuple of ints: MARK ints TUPLE.
    pub fn ints(mut self, v: &[i64]) -> Self {
        self.0.push(b'(');
        for &x in v {
            self = self.int(x);
        }
        self.0.push(b't');
        self
    }
    /// `_rebuild_tensor_v2(storage(FloatStorage, key), offset, shape, stride, False, OrderedDict())`.
    pub fn tensor(self, key: &str, numel: i64, offset: i64, shape: &[i64], stride: &[i64]) -> Self {
        self.global("torch._utils", "_rebuild_tensor_v2")
            .raw(b"((")
            .str("storage")
            .global("torch", "FloatStorage")
            .str(key)
            .str("cpu")
            .int(numel)
            .raw(b"tQ")
            .int(offset)
            .ints(shape)
            .ints(stride)
            .raw(b"\x89")
            .global("collections", "OrderedDict")
            .raw(b")R")
            .raw(b"tR")
    }
    /// STOP.
    pub fn stop(mut self) -> Vec<u8> {
        self.0.push(b'.');
        self.0
    }
}

/// A state dict `{name: tensor}` over storage "0", plus `extra` pickle ops (key/value
/// pairs) inside the same SETITEMS.
pub fn state_dict(
    name: &str,
    offset: i64,
    shape: &[i64],
    stride: &[i64],
    numel: i64,
    extra: &[u8],
) -> Vec<u8> {
    Pickle::new()
        .global("collections", "OrderedDict")
        .raw(b")R(")
        .str(name)
        .tensor("0", numel, offset, shape, stride)
        .raw(extra)
        .raw(b"u")
        .stop()
}

/// Writes `bytes` to `dir/name` and returns the path.
pub fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}
