//! FAST on one 752×480 EuRoC frame (goal ≤ 1 ms), a 4-level pyramid build, and KLT tracking
//! of the ~300 corners of the KLT fixture (640×400, 21×21 window, levels 0–3).

// Benchmark set-up: a failed unwrap is a broken benchmark.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
use criterion::{Criterion, criterion_group, criterion_main};
use msckf::{FastConfig, FastDetector, FlowPyramid, KltConfig, KltTracker, Pyramid};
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
    klt(c);
}

fn load(rel: &str) -> image::GrayImage {
    let path = format!("{}/tests/data/{rel}", env!("CARGO_MANIFEST_DIR"));
    match image::open(&path) {
        Ok(img) => img.into_luma8(),
        Err(e) => panic!("benchmark image {path}: {e}"),
    }
}

fn klt(c: &mut Criterion) {
    let (a, b) = (load("klt/prev.png"), load("klt/shift_small.png"));
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/klt/shift_small.csv"
    ))
    .unwrap_or_default();
    let points: Vec<(f32, f32)> = text
        .lines()
        .skip(1)
        .filter_map(|l| {
            let mut f = l.split(',').map(|v| v.parse::<f32>().ok());
            Some((f.next()??, f.next()??))
        })
        .collect();
    let (w, h) = a.dimensions();
    let (Ok(mut pa), Ok(mut pb)) = (FlowPyramid::new(w, h, 4), FlowPyramid::new(w, h, 4)) else {
        panic!("pyramids for {w}×{h}");
    };
    c.bench_function("flow-pyramid/640x400/4-levels", |bch| {
        bch.iter(|| pa.build(black_box(&a)))
    });
    let _ = (pa.build(&a), pb.build(&b));
    let mut out = Vec::with_capacity(points.len());
    for (name, fb) in [("fb", Some(1.0)), ("no-fb", None)] {
        let Ok(mut tracker) = KltTracker::new(KltConfig {
            forward_backward: fb,
            ..KltConfig::default()
        }) else {
            panic!("tracker");
        };
        c.bench_function(&format!("klt/{}-points/{name}", points.len()), |bch| {
            bch.iter(|| tracker.track(&pa, &pb, black_box(&points), None, &mut out))
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
