//! Exact conversion between decimal seconds in text files and integer µs, so text round trips are
//! bit-identical (no float rounding of timestamps).

/// Parses a non-negative decimal number of seconds (`12`, `0.000123`, `1.5e-3` is refused) into µs;
/// digits beyond the 6th decimal are rounded half up. `None` for anything that is not such a number.
pub fn parse_seconds_us(s: &str) -> Option<u64> {
    let (int, frac) = match s.split_once('.') {
        Some((i, f)) => (i, f),
        None => (s, ""),
    };
    if (int.is_empty() && frac.is_empty())
        || !int.bytes().all(|b| b.is_ascii_digit())
        || !frac.bytes().all(|b| b.is_ascii_digit())
    {
        return None;
    }
    let whole: u64 = if int.is_empty() { 0 } else { int.parse().ok()? };
    let mut micros: u64 = 0;
    for i in 0..6 {
        let d = frac.as_bytes().get(i).map_or(0, |b| u64::from(b - b'0'));
        micros = micros * 10 + d;
    }
    if frac.as_bytes().get(6).is_some_and(|&b| b >= b'5') {
        micros += 1;
    }
    whole.checked_mul(1_000_000)?.checked_add(micros)
}

/// Formats µs as decimal seconds with exactly six decimals (`1.000250`).
pub fn format_seconds_us(t_us: u64) -> String {
    format!("{}.{:06}", t_us / 1_000_000, t_us % 1_000_000)
}

#[cfg(test)]
mod test {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn parses_exactly() {
        assert_eq!(parse_seconds_us("0.000001"), Some(1));
        assert_eq!(parse_seconds_us("12"), Some(12_000_000));
        assert_eq!(parse_seconds_us("1.5"), Some(1_500_000));
        assert_eq!(parse_seconds_us(".25"), Some(250_000));
        assert_eq!(parse_seconds_us("0.0000015"), Some(2));
        assert_eq!(parse_seconds_us("-1"), None);
        assert_eq!(parse_seconds_us("1e-3"), None);
        assert_eq!(parse_seconds_us(""), None);
        assert_eq!(parse_seconds_us("."), None);
        assert_eq!(parse_seconds_us("99999999999999999999"), None);
    }

    proptest! {
        #[test]
        fn round_trips(t in 0u64..u64::MAX / 2) {
            prop_assert_eq!(parse_seconds_us(&format_seconds_us(t)), Some(t));
        }
    }
}
