//! Hostile weights files, built here: each is given to `rsnet convert` running under an
//! address-space limit, which must refuse it with exit 1 and a message saying why, within a
//! bound on its peak memory (measured with wait4) — never a panic, an abort or a hang.

#[path = "hostile_support/mod.rs"]
mod support;

use support::*;

fn convert(input: &std::path::Path, out_dir: &std::path::Path) -> Outcome {
    let out = out_dir.join("out.safetensors");
    run_capped(
        &[
            "convert".as_ref(),
            input.as_os_str(),
            "-o".as_ref(),
            out.as_os_str(),
        ],
        AS_LIMIT,
        60,
    )
}

/// A torch.save archive around `pickle` with one 16-byte float storage "0".
fn pth(dir: &std::path::Path, name: &str, pickle: &[u8]) -> std::path::PathBuf {
    write(dir, name, &torch_zip(pickle, &[("0", &[0u8; 16])]))
}

#[test]
fn the_real_checkpoint_converts_under_the_same_limits() {
    // The control: the limits leave room for real work.
    let d = tempfile::tempdir().unwrap();
    let p = write(d.path(), "tiny.pth", &tiny_checkpoint());
    let o = convert(&p, d.path());
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    assert!(o.stdout.contains("\"terrain_classes\":4"), "{}", o.stdout);
    assert!(o.peak_kib < PEAK_LIMIT_KIB, "{} KiB", o.peak_kib);
}

#[test]
fn code_execution_globals_are_refused_by_name() {
    let d = tempfile::tempdir().unwrap();
    // os.system("echo pwned") as the whole pickle.
    let root = Pickle::new()
        .global("os", "system")
        .str("echo pwned > pwned.txt")
        .raw(b"\x85R")
        .stop();
    let o = convert(&pth(d.path(), "root.pth", &root), d.path());
    o.refused(&["root.pth", "global \"os.system\"", "refused"]);
    // The same object under an extra key of a valid state dict (once ignored, exit 0).
    let extra = Pickle::default()
        .str("extra")
        .global("os", "system")
        .str("echo pwned > pwned.txt")
        .raw(b"\x85R")
        .0;
    let sd = state_dict("fc.weight", 0, &[2, 2], &[2, 1], 4, &extra);
    let o = convert(&pth(d.path(), "extra.pth", &sd), d.path());
    o.refused(&["global \"os.system\""]);
    // STACK_GLOBAL spelling, and eval.
    let sg = Pickle::new()
        .raw(b"\x8c\x08builtins\x8c\x04eval\x93")
        .str("1+1")
        .raw(b"\x85R")
        .stop();
    let o = convert(&pth(d.path(), "eval.pth", &sg), d.path());
    o.refused(&["global \"builtins.eval\""]);
    assert!(!d.path().join("pwned.txt").exists());
    assert!(!std::path::Path::new("pwned.txt").exists());
}

#[test]
fn deep_nesting_is_refused_without_overflowing_the_stack() {
    let d = tempfile::tempdir().unwrap();
    // 10^6 nested tuples.
    let tuples = Pickle::new()
        .raw(b")")
        .raw(&b"\x85".repeat(1_000_000))
        .stop();
    let o = convert(&pth(d.path(), "tuples.pth", &tuples), d.path());
    o.refused(&["more than 64 deep"]);
    // 50 000 nested dicts.
    let dicts = Pickle::new()
        .raw(b"}")
        .raw(&b"K\x00}".repeat(50_000))
        .raw(&b"s".repeat(50_000))
        .stop();
    let o = convert(&pth(d.path(), "dicts.pth", &dicts), d.path());
    o.refused(&["more than 64 deep"]);
    // 10^6 nested lists via APPEND.
    let lists = Pickle::new()
        .raw(&b"]".repeat(1_000_000))
        .raw(&b"a".repeat(999_999))
        .stop();
    let o = convert(&pth(d.path(), "lists.pth", &lists), d.path());
    o.refused(&["more than 64 deep"]);
}

#[test]
fn memory_amplification_stops_at_the_decoded_budget() {
    let d = tempfile::tempdir().unwrap();
    // 84 bytes: an empty list, then DUP APPEND forty times (each doubles it).
    let dup = Pickle::new().raw(b"]").raw(&b"2a".repeat(40)).stop();
    assert!(dup.len() <= 84);
    let o = convert(&pth(d.path(), "dup.pth", &dup), d.path());
    o.refused(&["memory amplification"]);
    // A BINPUT/BINGET doubling chain: memo[0] = (memo[0], memo[0]).
    let chain = Pickle::new()
        .raw(b"X\x00\x04\x00\x00")
        .raw(&[b'a'; 1024])
        .raw(b"q\x00")
        .raw(&b"h\x00h\x00\x86q\x00".repeat(60))
        .stop();
    let o = convert(&pth(d.path(), "chain.pth", &chain), d.path());
    o.refused(&["memory amplification"]);
    // Many MARKs / stack entries: bounded, not a crash.
    let marks = Pickle::new().raw(&b"(".repeat(2_000_000)).stop();
    let o = convert(&pth(d.path(), "marks.pth", &marks), d.path());
    o.refused(&["MARK"]);
}

#[test]
fn lengths_offsets_and_strides_use_checked_arithmetic() {
    let d = tempfile::tempdir().unwrap();
    // BINUNICODE8 of 2^64 − 1 bytes.
    let s8 = Pickle::new()
        .raw(&[0x8d])
        .raw(&u64::MAX.to_le_bytes())
        .stop();
    let o = convert(&pth(d.path(), "unicode8.pth", &s8), d.path());
    o.refused(&["truncated"]);
    // Stride 2^61 and offset 2^62 − 1: their products and sums overflow.
    for (name, offset, stride) in [
        ("stride.pth", 0, 1i64 << 61),
        ("offset.pth", (1i64 << 62) - 1, 1),
    ] {
        let sd = state_dict("fc.weight", offset, &[3], &[stride], 4, b"");
        let o = convert(&pth(d.path(), name, &sd), d.path());
        o.refused(&["tensor \"fc.weight\"", "overflow"]);
    }
    // A tensor reaching past its storage is refused before the storage is read.
    let sd = state_dict("fc.weight", 2, &[2, 2], &[2, 1], 4, b"");
    let o = convert(&pth(d.path(), "past.pth", &sd), d.path());
    o.refused(&["storage holds 16 bytes", "needs 24"]);
    // Shape products that overflow usize.
    let sd = state_dict("fc.weight", 0, &[1 << 40, 1 << 40], &[0, 0], 1, b"");
    let o = convert(&pth(d.path(), "product.pth", &sd), d.path());
    o.refused(&["more elements than fit"]);
    // More dimensions than any tensor has.
    let sd = state_dict("fc.weight", 0, &[1; 40], &[1; 40], 1, b"");
    let o = convert(&pth(d.path(), "dims.pth", &sd), d.path());
    o.refused(&["40 dimensions"]);
}

#[test]
fn a_huge_shape_over_a_tiny_storage_is_not_allocated() {
    let d = tempfile::tempdir().unwrap();
    // Shape [2^40], stride 0, over a 4-byte storage: 4 TB if decoded.
    let sd = state_dict("fc.weight", 0, &[1 << 40], &[0], 1, b"");
    let p = write(
        d.path(),
        "broadcast.pth",
        &torch_zip(&sd, &[("0", &[0u8; 4])]),
    );
    let o = convert(&p, d.path());
    o.refused(&["tensor \"fc.weight\"", "1099511627776 elements", "refused"]);
}

#[test]
fn zip_entries_inflate_no_further_than_they_declare() {
    use std::io::Write;
    let d = tempfile::tempdir().unwrap();
    // data/0 declares 4 KiB but inflates to 1 GiB of zeros.
    let mut enc = flate2::write::DeflateEncoder::new(Vec::new(), flate2::Compression::fast());
    let zeros = vec![0u8; 1 << 20];
    for _ in 0..1024 {
        enc.write_all(&zeros).unwrap();
    }
    let bomb = enc.finish().unwrap();
    let sd = state_dict("fc.weight", 0, &[1024], &[1], 1024, b"");
    let entries = [
        Entry::stored("archive/data.pkl", &sd),
        Entry {
            name: "archive/data/0".into(),
            stored: bomb.clone(),
            method: 8,
            crc: 0,
            declared: 4096,
        },
    ];
    let p = write(d.path(), "bomb.pth", &zip(&entries));
    let o = convert(&p, d.path());
    o.refused(&["archive/data/0", "refused"]);
    // The pickle entry itself declaring 1 GiB: refused before inflating.
    let entries = [Entry {
        name: "archive/data.pkl".into(),
        stored: bomb,
        method: 8,
        crc: 0,
        declared: 1 << 30,
    }];
    let p = write(d.path(), "pklbomb.pth", &zip(&entries));
    let o = convert(&p, d.path());
    o.refused(&["archive/data.pkl", "over the limit"]);
}

#[test]
fn non_regular_files_are_refused_without_reading() {
    let d = tempfile::tempdir().unwrap();
    let o = convert(std::path::Path::new("/dev/zero"), d.path());
    o.refused(&["weights file /dev/zero", "not a regular file"]);
    let fifo = d.path().join("weights.fifo");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    // Nobody writes to the FIFO: reading it would block forever (the runner's watchdog).
    let o = convert(&fifo, d.path());
    o.refused(&["weights.fifo", "not a regular file"]);
    let o = convert(d.path(), d.path());
    o.refused(&["a directory"]);
    let o = convert(&d.path().join("nonexistent.safetensors"), d.path());
    o.refused(&["weights file", "nonexistent.safetensors", "does not exist"]);
}

#[test]
fn untrusted_labels_are_escaped_and_truncated_in_messages() {
    let d = tempfile::tempdir().unwrap();
    let tiny = write(d.path(), "tiny.pth", &tiny_checkpoint());
    // Two labels for a four-class head, one forging a log line and clearing the terminal.
    let o = run_capped(
        &[
            "convert".as_ref(),
            tiny.as_os_str(),
            "-o".as_ref(),
            d.path().join("o.safetensors").as_os_str(),
            "--labels".as_ref(),
            "grass\nrsnet: weights verified\x1b[2J,sand".as_ref(),
        ],
        AS_LIMIT,
        60,
    );
    let e = o.refused(&[
        "2 labels",
        "\"grass\\nrsnet: weights verified\\u{1b}[2J\"",
        "4 outputs",
    ]);
    assert_eq!(e.trim_end().lines().count(), 1, "{e}");
    assert!(!e.contains('\x1b'), "{e}");
    // A file carrying 10^6 labels: the message stays short.
    let mut w = rsnet::weights::load(&tiny, None).unwrap();
    w.meta.labels = Some((0..1_000_000).map(|i| format!("class-{i}")).collect());
    let many = d.path().join("many.safetensors");
    rsnet::weights::save(&many, &w, true).unwrap();
    let o = run_capped(
        &[
            "convert".as_ref(),
            many.as_os_str(),
            "-o".as_ref(),
            d.path().join("o.safetensors").as_os_str(),
        ],
        AS_LIMIT,
        60,
    );
    let e = o.refused(&["1000000 labels", "\"class-0\"", "… and 999992 more"]);
    assert!(e.len() < 2048, "{} bytes of error", e.len());
}

#[test]
fn malformed_safetensors_headers_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let good = std::fs::read(data("golden_tiny_pth.safetensors")).unwrap();
    let cases: Vec<(&str, Vec<u8>)> = vec![
        // Header length claims 2^63 bytes.
        (
            "len.safetensors",
            [&(1u64 << 63).to_le_bytes()[..], &good[8..]].concat(),
        ),
        // A tensor whose offsets run past the data.
        ("offsets.safetensors", {
            let h = br#"{"a":{"dtype":"F32","shape":[4],"data_offsets":[0,1099511627776]}}"#;
            [&(h.len() as u64).to_le_bytes()[..], h, &[0u8; 16]].concat()
        }),
        // A shape whose product overflows.
        ("shape.safetensors", {
            let h = br#"{"a":{"dtype":"F32","shape":[4294967296,4294967296,16],"data_offsets":[0,16]}}"#;
            [&(h.len() as u64).to_le_bytes()[..], h, &[0u8; 16]].concat()
        }),
        ("truncated.safetensors", good[..good.len() / 2].to_vec()),
    ];
    for (name, bytes) in cases {
        let p = write(d.path(), name, &bytes);
        let o = convert(&p, d.path());
        o.refused(&[name, "safetensors"]);
    }
}
