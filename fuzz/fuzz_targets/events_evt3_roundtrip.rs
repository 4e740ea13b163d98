//! Writers then readers: any ordered event list written as EVT 3.0, EVT 2.0 or AEDAT 4 reads back
//! exactly (long gaps, large absolute times, same-time runs that vectorise included).
#![no_main]

use libfuzzer_sys::fuzz_target;
use posestreamer_drivers::events::aedat4::{Aedat4Reader, Aedat4Writer, Compression};
use posestreamer_drivers::events::evt2::{Evt2Reader, Evt2Writer};
use posestreamer_drivers::events::evt3::{Evt3Reader, Evt3Writer};
use posestreamer_hal::{Event, EventSource, Polarity};

const RES: (u16, u16) = (1280, 720);

fn read_back<S: EventSource>(mut r: S) -> Vec<Event> {
    let mut all = Vec::new();
    let mut buf = vec![Event::default(); 7];
    loop {
        let n = r.read(&mut buf, u64::MAX).expect("our own file reads back");
        all.extend_from_slice(&buf[..n]);
        if n == 0 && r.is_finished() {
            return all;
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let mut t: u64 = match data.first() {
        Some(&b) if b & 1 == 1 => 1_600_000_000_000_000 + u64::from(b) * 977,
        _ => 0,
    };
    let events: Vec<Event> = data
        .chunks_exact(5)
        .map(|c| {
            // Small steps mostly; a set top bit makes a long gap (up to ~2^31 µs).
            let dt = if c[0] & 0x80 != 0 {
                u64::from(c[0] & 0x7f) << 24
            } else {
                u64::from(c[0] >> 4)
            };
            t += dt;
            Event {
                t_us: t,
                x: u16::from_le_bytes([c[1], c[2] & 0x07]) % RES.0,
                y: u16::from(c[3]) * 3 % RES.1,
                polarity: Polarity::from_bit(c[4] & 1),
            }
        })
        .collect();
    let mut w = Evt3Writer::new(Vec::new(), RES).unwrap();
    w.write(&events).unwrap();
    let b = w.finish().unwrap();
    assert_eq!(
        read_back(Evt3Reader::new(b.as_slice(), None).unwrap()),
        events
    );
    let mut w = Evt2Writer::new(Vec::new(), RES).unwrap();
    w.write(&events).unwrap();
    let b = w.finish().unwrap();
    assert_eq!(
        read_back(Evt2Reader::new(b.as_slice(), None).unwrap()),
        events
    );
    let mut w = Aedat4Writer::new(Vec::new(), RES, Compression::Lz4).unwrap();
    w.write(&events).unwrap();
    let b = w.finish().unwrap();
    assert_eq!(
        read_back(Aedat4Reader::new(b.as_slice(), None).unwrap()),
        events
    );
});
