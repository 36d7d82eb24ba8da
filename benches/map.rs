//! Criterion: the built-in segmenters on a synthetic 1280×720 frame (one thread: the
//! segmenters are single-threaded), the whole `segment` stage of `rsnet map`: box-average to
//! the 640-px working size, Lab, SLIC or Felzenszwalb–Huttenlocher, colour merging, labels
//! back to full size. `rsnet bench map` times the whole frame (network included).

use criterion::{criterion_group, criterion_main, Criterion};
use rsnet::perception::felzenszwalb::FelzenszwalbParams;
use rsnet::perception::pipeline::synthetic_frame;
use rsnet::perception::segmenter::{segment, Method, SegmenterOptions};
use rsnet::perception::slic::SlicParams;

fn segmenters(c: &mut Criterion) {
    let frame = synthetic_frame(1280, 720).unwrap();
    let mut g = c.benchmark_group("segment/1280x720");
    g.sample_size(20);
    for (name, method) in [
        ("slic", Method::Slic(SlicParams::default())),
        (
            "felzenszwalb",
            Method::Felzenszwalb(FelzenszwalbParams::default()),
        ),
    ] {
        let o = SegmenterOptions {
            method,
            ..SegmenterOptions::default()
        };
        g.bench_function(name, |b| {
            b.iter(|| segment(std::hint::black_box(&frame), &o).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, segmenters);
criterion_main!(benches);
