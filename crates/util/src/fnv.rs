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

/// The checksum of `r`'s remaining bytes and their count, what checked files carry
/// (HDF5 through [`crate::h5`], safetensors checkpoints): 64-bit FNV-1a over
/// little-endian words in four interleaved lanes (memory-bound rather than bound by one
/// multiply chain), the tail bytewise, the lanes folded into one value. Every step is a
/// bijection of its lane's state, so one changed byte always changes the result.
pub fn checksum(r: &mut impl std::io::Read) -> std::io::Result<(u64, u64)> {
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    let mut lanes = [Fnv::BASIS; 4];
    let mut buf = vec![0u8; 1 << 20];
    let (mut fill, mut total) = (0usize, 0u64);
    loop {
        let n = r.read(&mut buf[fill..])?;
        fill += n;
        total += n as u64;
        let whole = if n == 0 { 0 } else { fill / 32 * 32 };
        for chunk in buf[..whole].chunks_exact(32) {
            for (k, lane) in lanes.iter_mut().enumerate() {
                let mut w = [0u8; 8];
                w.copy_from_slice(&chunk[8 * k..8 * k + 8]);
                *lane = (*lane ^ u64::from_le_bytes(w)).wrapping_mul(PRIME);
            }
        }
        buf.copy_within(whole..fill, 0);
        fill -= whole;
        if n == 0 {
            break;
        }
    }
    let mut h = Fnv::new();
    for &b in &buf[..fill] {
        lanes[0] = (lanes[0] ^ u64::from(b)).wrapping_mul(PRIME);
    }
    for lane in lanes {
        h.word(lane);
    }
    h.word(total);
    Ok((h.value(), total))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Read;

    #[test]
    fn the_checksum_is_the_same_in_any_read_sizes_and_sees_every_word() {
        let data: Vec<u8> = (0..100_003u32).map(|i| (i * 7 + i / 13) as u8).collect();
        let whole = checksum(&mut data.as_slice()).unwrap();
        assert_eq!(whole.1, data.len() as u64);
        // A reader that hands out odd-sized pieces.
        struct Drip<'a>(&'a [u8], usize);
        impl Read for Drip<'_> {
            fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
                self.1 = self.1 % 97 + 1;
                let n = self.1.min(out.len()).min(self.0.len());
                out[..n].copy_from_slice(&self.0[..n]);
                self.0 = &self.0[n..];
                Ok(n)
            }
        }
        assert_eq!(checksum(&mut Drip(&data, 0)).unwrap(), whole);
        // Swapping two words (same bytes, another order) changes it, as does one bit.
        let mut swapped = data.clone();
        swapped[..16].rotate_left(8);
        assert_ne!(checksum(&mut swapped.as_slice()).unwrap().0, whole.0);
        let mut bit = data.clone();
        bit[100_002] ^= 0x80;
        assert_ne!(checksum(&mut bit.as_slice()).unwrap().0, whole.0);
    }

    #[test]
    fn a_short_input_is_bytewise_fnv1a_in_the_first_lane() {
        // Under 32 bytes nothing reaches the word lanes: lane 0 is plain FNV-1a
        // ("foobar", the reference's vector), lanes 1–3 stay at the basis.
        let mut want = Fnv::new();
        want.word(0x8594_4171_f739_67e8);
        for _ in 0..3 {
            want.word(Fnv::BASIS);
        }
        want.word(6);
        assert_eq!(checksum(&mut &b"foobar"[..]).unwrap(), (want.value(), 6));
    }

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
