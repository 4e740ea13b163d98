//! Decoding speed of the event-format readers on the real Gen3 recording (521 k events): EVT 2.0 as
//! recorded, and the same events re-encoded by our writers as EVT 3.0 and AEDAT 4 (LZ4). Throughput
//! is reported in events per second (target: EVT 2.0 ≥ 100 M/s, EVT 3.0 ≥ 50 M/s on one core).
#![allow(clippy::unwrap_used, missing_docs)]

use std::path::{Path, PathBuf};

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use posestreamer_drivers::events::aedat4::{Aedat4Reader, Aedat4Writer, Compression};
use posestreamer_drivers::events::evt2::Evt2Reader;
use posestreamer_drivers::events::evt3::{Evt3Reader, Evt3Writer};
use posestreamer_hal::{Event, EventSource};

fn gen3() -> PathBuf {
    const NAME: &str = "prophesee-gen3-evt2.raw";
    if let Some(d) = std::env::var_os("POSESTREAMER_DATA") {
        return Path::new(&d).join(NAME);
    }
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .ancestors()
        .map(|d| d.join("shared/data").join(NAME))
        .find(|p| p.exists())
        .expect(
            "prophesee-gen3-evt2.raw in a shared/data folder above the crate, or POSESTREAMER_DATA",
        )
}

/// Drains a source into a reused buffer; returns the event count and a checksum of the times.
fn drain<S: EventSource>(r: &mut S, buf: &mut [Event]) -> (usize, u64) {
    let mut n = 0;
    let mut sum = 0u64;
    loop {
        let k = r.read(buf, u64::MAX).unwrap();
        if let Some(e) = buf[..k].last() {
            sum = sum.wrapping_add(e.t_us);
        }
        n += k;
        if k == 0 && r.is_finished() {
            return (n, sum);
        }
    }
}

fn bench(c: &mut Criterion) {
    let evt2 = std::fs::read(gen3()).unwrap();
    let mut buf = vec![Event::default(); 1 << 16];
    let events: Vec<Event> = {
        let mut r = Evt2Reader::new(evt2.as_slice(), None).unwrap();
        let mut all = Vec::new();
        loop {
            let k = r.read(&mut buf, u64::MAX).unwrap();
            all.extend_from_slice(&buf[..k]);
            if k == 0 && r.is_finished() {
                break all;
            }
        }
    };
    let mut w = Evt3Writer::new(Vec::new(), (640, 480)).unwrap();
    w.write(&events).unwrap();
    let evt3 = w.finish().unwrap();
    let mut w = Aedat4Writer::new(Vec::new(), (640, 480), Compression::Lz4).unwrap();
    w.write(&events).unwrap();
    let aedat = w.finish().unwrap();

    let mut g = c.benchmark_group("event_decode");
    g.throughput(Throughput::Elements(events.len() as u64));
    g.bench_function("evt2_gen3", |b| {
        b.iter(|| {
            drain(
                &mut Evt2Reader::new(evt2.as_slice(), None).unwrap(),
                &mut buf,
            )
        });
    });
    g.bench_function("evt3_gen3", |b| {
        b.iter(|| {
            drain(
                &mut Evt3Reader::new(evt3.as_slice(), None).unwrap(),
                &mut buf,
            )
        });
    });
    g.bench_function("aedat4_lz4_gen3", |b| {
        b.iter(|| {
            drain(
                &mut Aedat4Reader::new(aedat.as_slice(), None).unwrap(),
                &mut buf,
            )
        });
    });
    g.finish();
    let mut g = c.benchmark_group("event_encode");
    g.throughput(Throughput::Elements(events.len() as u64));
    g.bench_function("evt3_gen3", |b| {
        b.iter(|| {
            let mut w = Evt3Writer::new(Vec::with_capacity(evt3.len()), (640, 480)).unwrap();
            w.write(&events).unwrap();
            w.finish().unwrap().len()
        });
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
