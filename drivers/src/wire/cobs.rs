//! Consistent Overhead Byte Stuffing (Cheshire & Baker, 1999): removes every 0x00 from a packet so
//! that 0x00 can delimit packets on a byte stream (the native frame on serial, `DESIGN.md` §4.2).
//!
//! Encoding: the packet is cut at its zeros into blocks; each block is written as one code byte
//! `n` (1..=255) followed by its `n − 1` non-zero bytes, and a code below 255 stands for a zero
//! after its block (except at the very end). A run of 254 non-zero bytes gets the code 255 and no
//! implied zero. The delimiter (0x00) is not part of the encoding: the caller appends it.

use core::fmt;

/// Largest code: a block of 254 non-zero bytes with no zero after it.
const MAX_CODE: u8 = 0xFF;

/// Why a COBS buffer could not be encoded or decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Error {
    /// The output buffer is too small; `needed` bytes are required (a lower bound when decoding).
    BufferTooSmall {
        /// Bytes needed, at least.
        needed: usize,
    },
    /// A 0x00 byte inside the encoded data (0x00 only delimits packets), at this byte offset.
    ZeroByte {
        /// Byte offset in the encoded input.
        offset: usize,
    },
    /// A code byte at this offset announces more bytes than the input holds.
    Truncated {
        /// Byte offset of the code byte in the encoded input.
        offset: usize,
    },
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::BufferTooSmall { needed } => {
                write!(f, "COBS output buffer too small: {needed} bytes needed")
            }
            Self::ZeroByte { offset } => {
                write!(f, "COBS data holds a 0x00 byte at offset {offset}")
            }
            Self::Truncated { offset } => {
                write!(
                    f,
                    "COBS block at offset {offset} runs past the end of the data"
                )
            }
        }
    }
}

impl std::error::Error for Error {}

/// Most bytes [`encode`] writes for `len` input bytes: one code byte per started 254-byte block.
pub const fn max_encoded_len(len: usize) -> usize {
    len + len / 254 + 1
}

/// Encodes `src` into `dst` (without the trailing 0x00 delimiter); returns the encoded length.
///
/// The output holds no 0x00 byte and is at most [`max_encoded_len`]`(src.len())` long.
pub fn encode(src: &[u8], dst: &mut [u8]) -> Result<usize, Error> {
    let needed = max_encoded_len(src.len());
    if dst.len() < needed {
        // Compute the exact length so a caller with a just-big-enough buffer is not refused.
        let exact = encoded_len(src);
        if dst.len() < exact {
            return Err(Error::BufferTooSmall { needed: exact });
        }
    }
    let mut code_at = 0;
    let mut out = 1;
    let mut code: u8 = 1;
    for (i, &b) in src.iter().enumerate() {
        if b == 0 {
            dst[code_at] = code;
            code_at = out;
            out += 1;
            code = 1;
            continue;
        }
        dst[out] = b;
        out += 1;
        code += 1;
        if code == MAX_CODE {
            dst[code_at] = code;
            code = 1;
            if i + 1 < src.len() {
                code_at = out;
                out += 1;
            } else {
                // A full block ends the packet: no further (empty) block follows.
                return Ok(out);
            }
        }
    }
    dst[code_at] = code;
    Ok(out)
}

/// Exact length of the encoding of `src` (what [`encode`] returns).
pub fn encoded_len(src: &[u8]) -> usize {
    let mut len = 1;
    let mut run = 0usize;
    for (i, &b) in src.iter().enumerate() {
        if b == 0 {
            len += 1;
            run = 0;
            continue;
        }
        len += 1;
        run += 1;
        if run == 254 {
            run = 0;
            if i + 1 < src.len() {
                len += 1;
            }
        }
    }
    len
}

/// Decodes one COBS packet `src` (without its 0x00 delimiter) into `dst`; returns the decoded length.
pub fn decode(src: &[u8], dst: &mut [u8]) -> Result<usize, Error> {
    let mut i = 0;
    let mut out = 0;
    while i < src.len() {
        let code = src[i];
        if code == 0 {
            return Err(Error::ZeroByte { offset: i });
        }
        let n = usize::from(code) - 1;
        let end = i + 1 + n;
        if end > src.len() {
            return Err(Error::Truncated { offset: i });
        }
        let block = &src[i + 1..end];
        if let Some(z) = block.iter().position(|&b| b == 0) {
            return Err(Error::ZeroByte { offset: i + 1 + z });
        }
        let implied_zero = code != MAX_CODE && end < src.len();
        let want = out + n + usize::from(implied_zero);
        if want > dst.len() {
            return Err(Error::BufferTooSmall { needed: want });
        }
        dst[out..out + n].copy_from_slice(block);
        out += n;
        if implied_zero {
            dst[out] = 0;
            out += 1;
        }
        i = end;
    }
    Ok(out)
}

#[cfg(test)]
mod test {
    use super::*;
    use proptest::prelude::*;

    fn enc(src: &[u8]) -> Vec<u8> {
        let mut buf = vec![0xAA; max_encoded_len(src.len())];
        let n = encode(src, &mut buf).unwrap();
        buf.truncate(n);
        buf
    }

    fn dec(src: &[u8]) -> Result<Vec<u8>, Error> {
        let mut buf = vec![0; src.len()];
        let n = decode(src, &mut buf)?;
        buf.truncate(n);
        Ok(buf)
    }

    #[test]
    fn known_vectors() {
        // The examples of the COBS paper / Wikipedia.
        assert_eq!(enc(&[]), [0x01]);
        assert_eq!(enc(&[0x00]), [0x01, 0x01]);
        assert_eq!(enc(&[0x00, 0x00]), [0x01, 0x01, 0x01]);
        assert_eq!(
            enc(&[0x11, 0x22, 0x00, 0x33]),
            [0x03, 0x11, 0x22, 0x02, 0x33]
        );
        assert_eq!(
            enc(&[0x11, 0x00, 0x00, 0x00]),
            [0x02, 0x11, 0x01, 0x01, 0x01]
        );
        let run: Vec<u8> = (1..=254).collect();
        let mut want = vec![0xFF];
        want.extend_from_slice(&run);
        assert_eq!(enc(&run), want);
        let mut run255: Vec<u8> = (1..=254).collect();
        run255.push(0xFF);
        let mut want = vec![0xFF];
        want.extend(1..=254u8);
        want.extend_from_slice(&[0x02, 0xFF]);
        assert_eq!(enc(&run255), want);
    }

    #[test]
    fn rejects_bad_input_with_offsets() {
        assert_eq!(dec(&[0x03, 0x11]), Err(Error::Truncated { offset: 0 }));
        assert_eq!(dec(&[0x03, 0x11, 0x00]), Err(Error::ZeroByte { offset: 2 }));
        assert_eq!(dec(&[0x02, 0x11, 0x00]), Err(Error::ZeroByte { offset: 2 }));
        let mut small = [0u8; 1];
        assert_eq!(
            decode(&[0x03, 0x11, 0x22], &mut small),
            Err(Error::BufferTooSmall { needed: 2 })
        );
        assert_eq!(
            encode(&[1, 2, 3], &mut small),
            Err(Error::BufferTooSmall { needed: 4 })
        );
    }

    /// Bytes that are zero with probability `p_zero_pct` %.
    fn zero_heavy() -> impl Strategy<Value = Vec<u8>> {
        (0u32..=100).prop_flat_map(|p_zero_pct| {
            proptest::collection::vec(
                (0u32..100, 1u8..=255).prop_map(move |(r, b)| if r < p_zero_pct { 0 } else { b }),
                0..1200,
            )
        })
    }

    proptest! {
        #[test]
        fn round_trip_without_zeros(data in zero_heavy()) {
            let e = enc(&data);
            prop_assert!(!e.contains(&0));
            prop_assert!(e.len() <= max_encoded_len(data.len()));
            prop_assert_eq!(e.len(), encoded_len(&data));
            prop_assert_eq!(dec(&e).unwrap(), data);
        }

        #[test]
        fn round_trip_arbitrary(data in proptest::collection::vec(any::<u8>(), 0..600)) {
            let e = enc(&data);
            prop_assert!(!e.contains(&0));
            prop_assert_eq!(dec(&e).unwrap(), data);
        }

        #[test]
        fn decode_never_panics(data in proptest::collection::vec(any::<u8>(), 0..400)) {
            let mut out = vec![0u8; 400];
            let _ = decode(&data, &mut out);
        }
    }
}
