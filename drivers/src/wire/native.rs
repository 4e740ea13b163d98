//! The native pose frame of `DESIGN.md` §4.2: 64 bytes, little-endian, CRC-32 at the end.
//!
//! Read with the checked view [`Frame`] (after smoltcp's `Packet`), convert with [`FrameRepr`]
//! (`parse` / `emit`). On UDP one frame is one datagram; on serial each frame is COBS-encoded
//! ([`super::cobs`]) and followed by one 0x00 byte ([`encode_serial`]).
//!
//! | offset | type | field |
//! |---|---|---|
//! | 0 | `[u8; 4]` | magic `PSP1` |
//! | 4 | u16 | version = 1 |
//! | 6 | u16 | flags ([`PoseFlags`] bits) |
//! | 8 | u32 | sequence number (wraps) |
//! | 12 | u64 | `t_us`, sensor time of the pose, µs |
//! | 20 | f32 × 3 | position x, y, z, metres (output frame) |
//! | 32 | f32 × 4 | quaternion w, x, y, z (unit) |
//! | 48 | f32 | confidence 0..1 |
//! | 52 | u32 | `latency_us`, newest input used → send, µs |
//! | 56 | u32 | reserved, 0 |
//! | 60 | u32 | CRC-32 (IEEE, as `zlib.crc32`) of bytes 0..60 |

use core::fmt;

use posestreamer_hal::PoseFlags;

use super::{cobs, crc32};

/// Length of a native frame, bytes.
pub const FRAME_LEN: usize = 64;
/// The magic bytes at offset 0.
pub const MAGIC: [u8; 4] = *b"PSP1";
/// The frame layout version this module reads and writes.
pub const VERSION: u16 = 1;
/// Most bytes of one serial frame: COBS of 64 bytes plus the 0x00 delimiter.
pub const SERIAL_FRAME_MAX_LEN: usize = cobs::max_encoded_len(FRAME_LEN) + 1;

/// Byte ranges of the fields.
mod field {
    use core::ops::Range;

    pub const MAGIC: Range<usize> = 0..4;
    pub const VERSION: Range<usize> = 4..6;
    pub const FLAGS: Range<usize> = 6..8;
    pub const SEQUENCE: Range<usize> = 8..12;
    pub const T_US: Range<usize> = 12..20;
    pub const POSITION: usize = 20;
    pub const ORIENTATION: usize = 32;
    pub const CONFIDENCE: Range<usize> = 48..52;
    pub const LATENCY: Range<usize> = 52..56;
    pub const RESERVED: Range<usize> = 56..60;
    pub const CRC: Range<usize> = 60..64;
}

/// Why bytes are not a valid native frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Error {
    /// The buffer is shorter than [`FRAME_LEN`].
    Truncated {
        /// Bytes present.
        len: usize,
    },
    /// Bytes 0..4 are not `PSP1`.
    BadMagic {
        /// The bytes found.
        found: [u8; 4],
    },
    /// The version field (offset 4) is not [`VERSION`].
    BadVersion {
        /// The version found.
        found: u16,
    },
    /// The CRC at offset 60 does not match bytes 0..60.
    BadChecksum {
        /// CRC stored in the frame.
        stored: u32,
        /// CRC computed over bytes 0..60.
        computed: u32,
    },
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::Truncated { len } => {
                write!(f, "native frame truncated: {len} of {FRAME_LEN} bytes")
            }
            Self::BadMagic { found } => {
                write!(
                    f,
                    "native frame magic at offset 0 is {found:02x?}, not \"PSP1\""
                )
            }
            Self::BadVersion { found } => {
                write!(
                    f,
                    "native frame version at offset 4 is {found}, not {VERSION}"
                )
            }
            Self::BadChecksum { stored, computed } => write!(
                f,
                "native frame CRC at offset 60 is {stored:#010x}, bytes 0..60 give {computed:#010x}"
            ),
        }
    }
}

impl std::error::Error for Error {}

/// A read/write view of a native frame in a byte buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Frame<T: AsRef<[u8]>> {
    buffer: T,
}

fn rd<const N: usize>(b: &[u8], at: usize) -> [u8; N] {
    let mut out = [0u8; N];
    out.copy_from_slice(&b[at..at + N]);
    out
}

impl<T: AsRef<[u8]>> Frame<T> {
    /// Wraps a buffer without checking its length (accessors panic if it is shorter than 64 bytes).
    pub const fn new_unchecked(buffer: T) -> Self {
        Self { buffer }
    }

    /// Wraps a buffer after [`Self::check_len`].
    pub fn new_checked(buffer: T) -> Result<Self, Error> {
        let f = Self::new_unchecked(buffer);
        f.check_len()?;
        Ok(f)
    }

    /// Ensures the buffer holds at least [`FRAME_LEN`] bytes (extra bytes are ignored).
    pub fn check_len(&self) -> Result<(), Error> {
        let len = self.buffer.as_ref().len();
        if len < FRAME_LEN {
            return Err(Error::Truncated { len });
        }
        Ok(())
    }

    /// The wrapped buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    fn b(&self) -> &[u8] {
        self.buffer.as_ref()
    }

    /// Magic bytes (offset 0).
    pub fn magic(&self) -> [u8; 4] {
        rd(self.b(), field::MAGIC.start)
    }

    /// Layout version (offset 4).
    pub fn version(&self) -> u16 {
        u16::from_le_bytes(rd(self.b(), field::VERSION.start))
    }

    /// Status flags (offset 6).
    pub fn flags(&self) -> PoseFlags {
        PoseFlags(u16::from_le_bytes(rd(self.b(), field::FLAGS.start)))
    }

    /// Sequence number (offset 8), wraps at 2³².
    pub fn sequence(&self) -> u32 {
        u32::from_le_bytes(rd(self.b(), field::SEQUENCE.start))
    }

    /// Sensor time of the pose, µs (offset 12).
    pub fn t_us(&self) -> u64 {
        u64::from_le_bytes(rd(self.b(), field::T_US.start))
    }

    /// Position x, y, z in metres, output frame (offset 20).
    pub fn position_m(&self) -> [f32; 3] {
        let b = self.b();
        core::array::from_fn(|i| f32::from_le_bytes(rd(b, field::POSITION + 4 * i)))
    }

    /// Unit quaternion w, x, y, z (offset 32).
    pub fn orientation_wxyz(&self) -> [f32; 4] {
        let b = self.b();
        core::array::from_fn(|i| f32::from_le_bytes(rd(b, field::ORIENTATION + 4 * i)))
    }

    /// Confidence 0..1 (offset 48).
    pub fn confidence(&self) -> f32 {
        f32::from_le_bytes(rd(self.b(), field::CONFIDENCE.start))
    }

    /// Newest input used → send, µs (offset 52).
    pub fn latency_us(&self) -> u32 {
        u32::from_le_bytes(rd(self.b(), field::LATENCY.start))
    }

    /// Reserved word (offset 56), 0 in version 1.
    pub fn reserved(&self) -> u32 {
        u32::from_le_bytes(rd(self.b(), field::RESERVED.start))
    }

    /// The stored CRC (offset 60).
    pub fn checksum(&self) -> u32 {
        u32::from_le_bytes(rd(self.b(), field::CRC.start))
    }

    /// CRC-32 of bytes 0..60.
    pub fn compute_checksum(&self) -> u32 {
        crc32::checksum(&self.b()[..field::CRC.start])
    }

    /// True when the stored CRC matches bytes 0..60.
    pub fn verify_checksum(&self) -> bool {
        self.checksum() == self.compute_checksum()
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Frame<T> {
    fn bm(&mut self) -> &mut [u8] {
        self.buffer.as_mut()
    }

    /// Writes the magic `PSP1` and version 1.
    pub fn set_header(&mut self) {
        self.bm()[field::MAGIC].copy_from_slice(&MAGIC);
        self.bm()[field::VERSION].copy_from_slice(&VERSION.to_le_bytes());
    }

    /// Sets the status flags.
    pub fn set_flags(&mut self, v: PoseFlags) {
        self.bm()[field::FLAGS].copy_from_slice(&v.0.to_le_bytes());
    }

    /// Sets the sequence number.
    pub fn set_sequence(&mut self, v: u32) {
        self.bm()[field::SEQUENCE].copy_from_slice(&v.to_le_bytes());
    }

    /// Sets the sensor time, µs.
    pub fn set_t_us(&mut self, v: u64) {
        self.bm()[field::T_US].copy_from_slice(&v.to_le_bytes());
    }

    /// Sets the position, metres.
    pub fn set_position_m(&mut self, v: [f32; 3]) {
        for (i, c) in v.iter().enumerate() {
            let at = field::POSITION + 4 * i;
            self.bm()[at..at + 4].copy_from_slice(&c.to_le_bytes());
        }
    }

    /// Sets the quaternion, order w, x, y, z.
    pub fn set_orientation_wxyz(&mut self, v: [f32; 4]) {
        for (i, c) in v.iter().enumerate() {
            let at = field::ORIENTATION + 4 * i;
            self.bm()[at..at + 4].copy_from_slice(&c.to_le_bytes());
        }
    }

    /// Sets the confidence.
    pub fn set_confidence(&mut self, v: f32) {
        self.bm()[field::CONFIDENCE].copy_from_slice(&v.to_le_bytes());
    }

    /// Sets the latency, µs.
    pub fn set_latency_us(&mut self, v: u32) {
        self.bm()[field::LATENCY].copy_from_slice(&v.to_le_bytes());
    }

    /// Sets the reserved word (write 0 in version 1).
    pub fn set_reserved(&mut self, v: u32) {
        self.bm()[field::RESERVED].copy_from_slice(&v.to_le_bytes());
    }

    /// Computes the CRC of bytes 0..60 and stores it at offset 60.
    pub fn fill_checksum(&mut self) {
        let c = self.compute_checksum();
        self.bm()[field::CRC].copy_from_slice(&c.to_le_bytes());
    }
}

/// The content of a native frame, in host types.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameRepr {
    /// Status flags.
    pub flags: PoseFlags,
    /// Sequence number (wraps).
    pub sequence: u32,
    /// Sensor time of the pose, µs.
    pub t_us: u64,
    /// Position x, y, z, metres (output frame).
    pub position_m: [f32; 3],
    /// Unit quaternion w, x, y, z (output frame).
    pub orientation_wxyz: [f32; 4],
    /// Confidence 0..1.
    pub confidence: f32,
    /// Newest input used → send, µs.
    pub latency_us: u32,
}

impl FrameRepr {
    /// Parses a checked frame: magic, version and CRC must be right (the reserved word is ignored).
    pub fn parse<T: AsRef<[u8]>>(frame: &Frame<T>) -> Result<Self, Error> {
        frame.check_len()?;
        let magic = frame.magic();
        if magic != MAGIC {
            return Err(Error::BadMagic { found: magic });
        }
        if frame.version() != VERSION {
            return Err(Error::BadVersion {
                found: frame.version(),
            });
        }
        if !frame.verify_checksum() {
            return Err(Error::BadChecksum {
                stored: frame.checksum(),
                computed: frame.compute_checksum(),
            });
        }
        Ok(Self {
            flags: frame.flags(),
            sequence: frame.sequence(),
            t_us: frame.t_us(),
            position_m: frame.position_m(),
            orientation_wxyz: frame.orientation_wxyz(),
            confidence: frame.confidence(),
            latency_us: frame.latency_us(),
        })
    }

    /// Bytes [`Self::emit`] writes.
    pub const fn buffer_len(&self) -> usize {
        FRAME_LEN
    }

    /// Writes every field, reserved = 0, and the CRC.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, frame: &mut Frame<T>) {
        frame.set_header();
        frame.set_flags(self.flags);
        frame.set_sequence(self.sequence);
        frame.set_t_us(self.t_us);
        frame.set_position_m(self.position_m);
        frame.set_orientation_wxyz(self.orientation_wxyz);
        frame.set_confidence(self.confidence);
        frame.set_latency_us(self.latency_us);
        frame.set_reserved(0);
        frame.fill_checksum();
    }

    /// The frame as an owned 64-byte array.
    pub fn to_bytes(&self) -> [u8; FRAME_LEN] {
        let mut buf = [0u8; FRAME_LEN];
        self.emit(&mut Frame::new_unchecked(&mut buf[..]));
        buf
    }
}

/// Writes `repr` for a serial line: COBS-encoded, then one 0x00; returns the bytes written.
///
/// `out` must hold [`SERIAL_FRAME_MAX_LEN`] bytes.
pub fn encode_serial(repr: &FrameRepr, out: &mut [u8]) -> Result<usize, cobs::Error> {
    let raw = repr.to_bytes();
    let n = cobs::encode(&raw, out)?;
    let Some(slot) = out.get_mut(n) else {
        return Err(cobs::Error::BufferTooSmall { needed: n + 1 });
    };
    *slot = 0;
    Ok(n + 1)
}

#[cfg(test)]
mod test {
    use super::*;

    fn sample() -> FrameRepr {
        FrameRepr {
            flags: PoseFlags::TRACKING | PoseFlags::BUDGET_OVERRUN,
            sequence: 0xDEAD_BEEF,
            t_us: 0x0102_0304_0506_0708,
            position_m: [1.0, -2.0, 0.5],
            orientation_wxyz: [1.0, 0.0, -0.5, 0.25],
            confidence: 0.75,
            latency_us: 0x0000_1234,
        }
    }

    #[test]
    fn bytes_are_exactly_the_design_layout() {
        let bytes = sample().to_bytes();
        #[rustfmt::skip]
        let mut want: Vec<u8> = vec![
            b'P', b'S', b'P', b'1',            // 0: magic
            0x01, 0x00,                        // 4: version 1
            0x09, 0x00,                        // 6: flags tracking | overrun
            0xEF, 0xBE, 0xAD, 0xDE,            // 8: sequence
            0x08, 0x07, 0x06, 0x05, 0x04, 0x03, 0x02, 0x01, // 12: t_us
            0x00, 0x00, 0x80, 0x3F,            // 20: x = 1.0
            0x00, 0x00, 0x00, 0xC0,            // 24: y = -2.0
            0x00, 0x00, 0x00, 0x3F,            // 28: z = 0.5
            0x00, 0x00, 0x80, 0x3F,            // 32: w = 1.0
            0x00, 0x00, 0x00, 0x00,            // 36: x = 0.0
            0x00, 0x00, 0x00, 0xBF,            // 40: y = -0.5
            0x00, 0x00, 0x80, 0x3E,            // 44: z = 0.25
            0x00, 0x00, 0x40, 0x3F,            // 48: confidence 0.75
            0x34, 0x12, 0x00, 0x00,            // 52: latency_us
            0x00, 0x00, 0x00, 0x00,            // 56: reserved
        ];
        assert_eq!(want.len(), 60);
        let crc = crc32::checksum(&want);
        want.extend_from_slice(&crc.to_le_bytes()); // 60: CRC-32 of bytes 0..60, little-endian
        assert_eq!(bytes.to_vec(), want);
    }

    #[test]
    fn parse_round_trips_and_checks() {
        let repr = sample();
        let mut bytes = repr.to_bytes();
        assert_eq!(
            FrameRepr::parse(&Frame::new_checked(&bytes[..]).unwrap()),
            Ok(repr)
        );

        let short = &bytes[..63];
        assert_eq!(Frame::new_checked(short), Err(Error::Truncated { len: 63 }));

        bytes[30] ^= 0x40;
        let f = Frame::new_checked(&bytes[..]).unwrap();
        assert!(matches!(
            FrameRepr::parse(&f),
            Err(Error::BadChecksum { .. })
        ));

        let mut bad = repr.to_bytes();
        bad[0] = b'X';
        let f = Frame::new_checked(&bad[..]).unwrap();
        assert!(matches!(FrameRepr::parse(&f), Err(Error::BadMagic { .. })));

        let mut bad = repr.to_bytes();
        bad[4] = 2;
        let f = Frame::new_checked(&bad[..]).unwrap();
        assert_eq!(FrameRepr::parse(&f), Err(Error::BadVersion { found: 2 }));
    }

    #[test]
    fn every_single_bit_flip_is_caught() {
        let good = sample().to_bytes();
        for byte in 0..FRAME_LEN {
            for bit in 0..8 {
                let mut b = good;
                b[byte] ^= 1 << bit;
                let f = Frame::new_unchecked(&b[..]);
                assert!(
                    FrameRepr::parse(&f).is_err(),
                    "flip at byte {byte} bit {bit}"
                );
            }
        }
    }

    proptest::proptest! {
        #[test]
        fn parse_never_panics_and_accepts_only_valid(data in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..80)) {
            if let Ok(f) = Frame::new_checked(&data[..]) {
                if let Ok(r) = FrameRepr::parse(&f) {
                    proptest::prop_assert_eq!(&r.to_bytes()[..60], &data[..60]);
                }
            }
        }

        #[test]
        fn emit_parse_round_trip(seq in proptest::prelude::any::<u32>(), t in proptest::prelude::any::<u64>(), flags in 0u16..16, lat in proptest::prelude::any::<u32>()) {
            let r = FrameRepr { flags: PoseFlags(flags), sequence: seq, t_us: t, latency_us: lat, ..sample() };
            proptest::prop_assert_eq!(FrameRepr::parse(&Frame::new_unchecked(&r.to_bytes()[..])), Ok(r));
        }
    }

    #[test]
    fn serial_framing_is_cobs_then_zero() {
        let repr = sample();
        let mut out = [0u8; SERIAL_FRAME_MAX_LEN];
        let n = encode_serial(&repr, &mut out).unwrap();
        assert_eq!(out[n - 1], 0);
        assert!(!out[..n - 1].contains(&0));
        let mut raw = [0u8; FRAME_LEN];
        assert_eq!(cobs::decode(&out[..n - 1], &mut raw), Ok(FRAME_LEN));
        assert_eq!(raw, repr.to_bytes());
    }
}
