//! FAST on one 752×480 EuRoC frame (goal ≤ 1 ms) and a 4-level pyramid build.
use criterion::{Criterion, criterion_group, criterion_main};
use msckf::{FastConfig, FastDetector, Pyramid};
use std::hint::black_box;

fn frame() -> image::GrayImage {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/euroc/cam0/1403715273262142976.png"
    );
    match image::open(path) {
        Ok(img) => img.into_luma8(),
        Err(e) => panic!("benchmark image {path}: {e}"),
    }
}

fn bench(c: &mut Criterion) {
    let img = frame();
    let (w, h) = img.dimensions();
    let Ok(mut fast) = FastDetector::new(w, h) else {
        panic!("detector for {w}×{h}");
    };
    for (threshold, nms) in [(10, true), (20, true), (20, false)] {
        let config = FastConfig {
            threshold,
            nonmax_suppression: nms,
        };
        let name = format!(
            "fast9/752x480/t{threshold}/{}",
            if nms { "nms" } else { "raw" }
        );
        c.bench_function(&name, |b| {
            b.iter(|| fast.detect(black_box(&img), &config).map(|c| c.len()))
        });
    }
    let Ok(mut pyr) = Pyramid::new(w, h, 4) else {
        panic!("pyramid for {w}×{h}");
    };
    c.bench_function("pyramid/752x480/4-levels", |b| {
        b.iter(|| pyr.build(black_box(&img)))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
