//! 64-bit FNV-1a: a fingerprint that tells two inputs apart (a corpus, a checkpoint's
//! weights, a mesh, a benchmark) and mixes names into seeds — stable across runs and
//! platforms, not a cryptographic digest.

/// A streaming FNV-1a hasher over little-endian bytes.
#[derive(Debug, Clone, Copy)]
pub struct Fnv(u64);

impl Default for Fnv {
    fn default() -> Self {
        Self::new()
    }
}

impl Fnv {
    /// The FNV-1a offset basis (the hash of nothing).
    pub const BASIS: u64 = 0xcbf2_9ce4_8422_2325;
    const PRIME: u64 = 0x0000_0100_0000_01b3;

    pub fn new() -> Self {
        Self(Self::BASIS)
    }

    /// A hasher continuing from `state` (e.g. a seed mixed into the basis).
    pub fn from_state(state: u64) -> Self {
        Self(state)
    }

    pub fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.0 ^= u64::from(x);
            self.0 = self.0.wrapping_mul(Self::PRIME);
        }
    }

    /// One FNV-1a round on a whole 64-bit word instead of its bytes (cheaper, for seeds
    /// derived from many values).
    pub fn word(&mut self, w: u64) {
        self.0 = (self.0 ^ w).wrapping_mul(Self::PRIME);
    }

    pub fn f64s(&mut self, v: &[f64]) {
        for x in v {
            self.bytes(&x.to_le_bytes());
        }
    }

    pub fn u32s(&mut self, v: &[u32]) {
        for x in v {
            self.bytes(&x.to_le_bytes());
        }
    }

    pub fn value(&self) -> u64 {
        self.0
    }

    /// The value as 16 hex digits.
    pub fn hex(&self) -> String {
        format!("{:016x}", self.0)
    }
}

/// FNV-1a of a string's bytes: mixes object names into seeds and orders splits.
pub fn hash_str(s: &str) -> u64 {
    let mut f = Fnv::new();
    f.bytes(s.as_bytes());
    f.value()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_published_fnv1a_vectors() {
        // From the FNV reference (draft-eastlake-fnv): "", "a", "foobar".
        for (s, want) in [
            ("", 0xcbf2_9ce4_8422_2325u64),
            ("a", 0xaf63_dc4c_8601_ec8c),
            ("foobar", 0x8594_4171_f739_67e8),
        ] {
            assert_eq!(hash_str(s), want, "{s:?}");
        }
    }

    #[test]
    fn a_word_round_is_one_xor_and_multiply() {
        let mut f = Fnv::from_state(7);
        f.word(0x1234);
        assert_eq!(
            f.value(),
            (7u64 ^ 0x1234).wrapping_mul(0x0000_0100_0000_01b3)
        );
    }
}
