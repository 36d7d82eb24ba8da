//! Property tests: mutated and truncated real files — the torch.save checkpoint of the test
//! data (its pickle mutated and re-zipped, and the archive's raw bytes), the safetensors
//! goldens, and a saved cost map — given to the readers must give `Ok` or `Err`, never a
//! panic, within a memory cap. The cap is enforced by this binary's global allocator: an
//! allocation that would take the live heap past [`HEAP_CAP`] fails (and aborts the test
//! binary, which fails the run), and the peak is asserted after each property.

#[path = "hostile_support/mod.rs"]
mod support;

use proptest::prelude::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use support::*;

/// Live heap this test binary may hold, all tests together (each reader gets inputs of a
/// few hundred KiB; the readers' own budgets are far below this).
const HEAP_CAP: usize = 768 << 20;

struct Capped;
static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Capped {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let now = LIVE.fetch_add(l.size(), Ordering::SeqCst) + l.size();
        if now > HEAP_CAP {
            LIVE.fetch_sub(l.size(), Ordering::SeqCst);
            return std::ptr::null_mut();
        }
        PEAK.fetch_max(now, Ordering::SeqCst);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        LIVE.fetch_sub(l.size(), Ordering::SeqCst);
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static GLOBAL: Capped = Capped;

fn assert_peak() {
    let peak = PEAK.load(Ordering::SeqCst);
    assert!(peak <= HEAP_CAP, "peak heap {peak} over {HEAP_CAP}");
}

/// One edit of a byte string.
#[derive(Clone, Debug)]
enum Edit {
    /// Set the byte at (index mod len).
    Byte(prop::sample::Index, u8),
    /// Overwrite 8 bytes with an extreme little-endian integer.
    Word(prop::sample::Index, u64),
    /// Cut the input at (index mod len).
    Truncate(prop::sample::Index),
    /// Repeat a slice of up to 64 bytes in place.
    Repeat(prop::sample::Index, u8, u8),
    /// Delete up to 64 bytes.
    Delete(prop::sample::Index, u8),
}

fn edit() -> impl Strategy<Value = Edit> {
    let extreme = prop_oneof![
        Just(0u64),
        Just(u64::MAX),
        Just(1 << 63),
        Just((1 << 62) - 1),
        Just(1 << 40),
        Just(u32::MAX as u64),
        any::<u64>(),
    ];
    prop_oneof![
        (any::<prop::sample::Index>(), any::<u8>()).prop_map(|(i, b)| Edit::Byte(i, b)),
        (any::<prop::sample::Index>(), extreme).prop_map(|(i, w)| Edit::Word(i, w)),
        any::<prop::sample::Index>().prop_map(Edit::Truncate),
        (any::<prop::sample::Index>(), 1u8..64, 1u8..16)
            .prop_map(|(i, n, k)| Edit::Repeat(i, n, k)),
        (any::<prop::sample::Index>(), 1u8..64).prop_map(|(i, n)| Edit::Delete(i, n)),
    ]
}

fn apply(mut v: Vec<u8>, edits: &[Edit]) -> Vec<u8> {
    for e in edits {
        if v.is_empty() {
            break;
        }
        match e {
            Edit::Byte(i, b) => {
                let i = i.index(v.len());
                v[i] = *b;
            }
            Edit::Word(i, w) => {
                let i = i.index(v.len());
                for (k, b) in w.to_le_bytes().iter().enumerate() {
                    if let Some(x) = v.get_mut(i + k) {
                        *x = *b;
                    }
                }
            }
            Edit::Truncate(i) => {
                let i = i.index(v.len());
                v.truncate(i);
            }
            Edit::Repeat(i, n, k) => {
                let i = i.index(v.len());
                let end = (i + *n as usize).min(v.len());
                let piece = v[i..end].to_vec();
                for _ in 0..*k {
                    v.splice(i..i, piece.iter().copied());
                }
            }
            Edit::Delete(i, n) => {
                let i = i.index(v.len());
                let end = (i + *n as usize).min(v.len());
                v.drain(i..end);
            }
        }
    }
    v
}

/// The checkpoint's entries, with `data.pkl` replaced by `pkl`, re-zipped (so the zip layer
/// is valid and the mutation reaches the pickle and tensor readers).
fn rezip(entries: &[(String, Vec<u8>)], pkl: &[u8]) -> Vec<u8> {
    let e: Vec<Entry> = entries
        .iter()
        .map(|(n, d)| {
            if n.ends_with("data.pkl") {
                Entry::stored(n, pkl)
            } else {
                Entry::stored(n, d)
            }
        })
        .collect();
    zip(&e)
}

/// The checkpoint's raw bytes, its entries, and its pickle.
type Checkpoint = (Vec<u8>, Vec<(String, Vec<u8>)>, Vec<u8>);

fn checkpoint() -> &'static Checkpoint {
    static C: std::sync::OnceLock<Checkpoint> = std::sync::OnceLock::new();
    C.get_or_init(|| {
        let raw = tiny_checkpoint();
        let entries = unzip(&raw);
        let pkl = entries
            .iter()
            .find(|(n, _)| n.ends_with("data.pkl"))
            .unwrap()
            .1
            .clone();
        (raw, entries, pkl)
    })
}

#[test]
fn the_unmutated_files_read() {
    let (raw, entries, pkl) = checkpoint();
    assert!(rsnet::weights::pickle::parse(pkl).is_ok());
    let (map, _) = rsnet::weights::pth::read(raw).unwrap();
    assert!(map.len() > 10);
    // Re-zipping changes nothing the reader sees.
    let (map2, _) = rsnet::weights::pth::read(&rezip(entries, pkl)).unwrap();
    assert_eq!(map.len(), map2.len());
    let st = std::fs::read(data("golden_tiny_pth.safetensors")).unwrap();
    assert!(rsnet::weights::safetensors::read(&st).is_ok());
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn mutated_pickles_parse_or_fail(edits in prop::collection::vec(edit(), 1..6)) {
        let (_, _, pkl) = checkpoint();
        let m = apply(pkl.clone(), &edits);
        let _ = rsnet::weights::pickle::parse(&m);
        assert_peak();
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn mutated_checkpoints_read_or_fail(edits in prop::collection::vec(edit(), 1..6), raw_bytes in any::<bool>()) {
        let (raw, entries, pkl) = checkpoint();
        let m = if raw_bytes {
            apply(raw.clone(), &edits)
        } else {
            rezip(entries, &apply(pkl.clone(), &edits))
        };
        if let Ok((map, _)) = rsnet::weights::pth::read(&m) {
            // What reads is checked against the network's contract without panicking.
            let _ = rsnet::model::Params::from_tensors(&map, std::path::Path::new("mutated.pth"));
        }
        assert_peak();
    }

    #[test]
    fn mutated_safetensors_read_or_fail(edits in prop::collection::vec(edit(), 1..6), which in 0usize..2) {
        let name = ["golden_tiny_pth.safetensors", "golden_64.safetensors"][which];
        static FILES: std::sync::OnceLock<Vec<Vec<u8>>> = std::sync::OnceLock::new();
        let files = FILES.get_or_init(|| {
            ["golden_tiny_pth.safetensors", "golden_64.safetensors"]
                .iter()
                .map(|n| std::fs::read(data(n)).unwrap())
                .collect()
        });
        let orig = &files[which];
        // Most edits land in the header, where the structure is.
        let header_len = (u64::from_le_bytes(orig[..8].try_into().unwrap()) as usize + 8).min(orig.len());
        let (head, tail) = orig.split_at(header_len);
        let mut m = apply(head.to_vec(), &edits);
        m.extend_from_slice(tail);
        match rsnet::weights::safetensors::read(&m) {
            Ok((map, _)) => {
                let _ = rsnet::model::Params::from_tensors(&map, std::path::Path::new(name));
            }
            Err(e) => prop_assert!(!e.is_empty(), "{name}: empty message"),
        }
        assert_peak();
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn mutated_cost_maps_load_or_fail(yaml_edits in prop::collection::vec(edit(), 0..4), png_edits in prop::collection::vec(edit(), 0..3)) {
        let d = tempfile::tempdir().unwrap();
        let mut m = rsnet::planner::CostMap::new(40, 30, 0.05, [-1.0, 2.0]).unwrap();
        m.fill_rect(-0.5, 2.2, 0.3, 2.9, 200);
        let yaml = d.path().join("m.yaml");
        m.save(&yaml).unwrap();
        let y = apply(std::fs::read(&yaml).unwrap(), &yaml_edits);
        std::fs::write(&yaml, y).unwrap();
        let png = d.path().join("m.png");
        let p = apply(std::fs::read(&png).unwrap(), &png_edits);
        std::fs::write(&png, p).unwrap();
        if let Ok(loaded) = rsnet::planner::CostMap::load(&yaml) {
            // Whatever loads is a valid map: its extent is finite.
            prop_assert!(loaded.extent().iter().all(|v| v.is_finite()));
        }
        assert_peak();
    }
}
