//! What a frame costs: tracking five fish in a 1280 x 720 frame (each found
//! near where it was, and from nothing: the whole frame searched), and
//! rendering one. `cargo bench -p shoal-track --bench track` (BENCHMARKS.md).
use criterion::{criterion_group, criterion_main, Criterion};
use shoal_proto::FishId;
use shoal_track::{
    BodyPose, CameraModel, Conditions, FishMarkers, FishPicture, MarkerLayout, SyntheticCamera,
    Tracker, TrackerConfig, PALETTE,
};
use shoal_twin::gait::GaitGenerator;
use shoal_twin::{FishParams, Gait, Twin};

/// Five fish swimming (their midlines from the twin), as the camera sees them.
fn scene() -> (CameraModel, Vec<FishPicture>, Vec<FishMarkers>) {
    let camera = CameraModel::overhead(1280, 720, [2.0, 1.0], 0.92, -2.0, 0.05, -0.08).unwrap();
    let p = FishParams::default();
    let mut pictures = Vec::new();
    let mut markers = Vec::new();
    for k in 0..5u8 {
        let mut twin = Twin::new(p.clone()).unwrap();
        twin.set_pose(
            0.3 + 0.3 * f64::from(k),
            0.15 + 0.17 * f64::from(k),
            30.0 * f64::from(k),
        );
        let mut g = GaitGenerator::new(p.active_body);
        g.set(Gait::Swim {
            frequency_hz: 3.0,
            amplitude_deg: 40.0,
            bias_deg: 0.0,
        });
        let mut exposure = Vec::new();
        for i in 0..25 {
            let s = twin.step(g.next_servo_deg(), 0.02);
            if i >= 23 {
                exposure.push(BodyPose {
                    x_m: s.x_m,
                    y_m: s.y_m,
                    heading_rad: s.heading_deg.to_radians(),
                    midline_m: s.midline_m.clone(),
                });
            }
        }
        let colour = PALETTE[usize::from(k)].1;
        pictures.push(FishPicture { colour, exposure });
        markers.push(FishMarkers {
            id: FishId::new(k + 1).unwrap(),
            colour,
        });
    }
    (camera, pictures, markers)
}

fn bench(c: &mut Criterion) {
    let (camera, pictures, markers) = scene();
    let mut synth = SyntheticCamera::new(
        camera.clone(),
        [2.0, 1.0],
        MarkerLayout::default(),
        Conditions::default(),
        3,
    );
    let frame = synth.render(0.0, &pictures, &[]);
    let mut tracker = Tracker::new(camera.clone(), &markers, TrackerConfig::default()).unwrap();
    let seen = tracker.track(&frame, 0.0).unwrap();
    assert!(
        seen.iter()
            .all(|s| matches!(s, shoal_track::Seen::Found { .. })),
        "{seen:?}"
    );
    let mut t = 0.0;
    c.bench_function("track 5 fish, 1280x720, each near where it was", |b| {
        b.iter(|| {
            t += 0.04;
            tracker.track(&frame, t).unwrap()
        })
    });
    c.bench_function("track 5 fish, 1280x720, from nothing (whole frame)", |b| {
        b.iter(|| {
            let mut fresh =
                Tracker::new(camera.clone(), &markers, TrackerConfig::default()).unwrap();
            fresh.track(&frame, 0.0).unwrap()
        })
    });
    c.bench_function("render 5 fish, 1280x720", |b| {
        b.iter(|| synth.render(0.0, &pictures, &[]))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
