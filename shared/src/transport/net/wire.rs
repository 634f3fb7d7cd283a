//! The samples on a zenoh link: the payload is the sample's own bytes (the
//! `#[repr(C)]` layout of shared/src/sample.rs, the one iceoryx2 carries and
//! include/ctc_samples.h describes), and a fixed attachment says what it is
//! and who sent it, so that a receiver can drop anything that is not its
//! peer's sample of its loop. The sender's id is only what the sender says;
//! a command's attachment also carries the secret its controller gave the
//! plant in the handshake (`handshake`), which no other peer has seen.

use crate::sample::{CommandSample, StateSample};

/// A sample type that can cross the network as its bytes.
///
/// # Safety
/// The type must be `#[repr(C)]` without padding (every byte of a value is
/// initialised) and every bit pattern of its size must be a valid value
/// (numbers only: no `bool`, enum, reference or pointer fields).
pub unsafe trait WireSample: Copy + Send + Sync + 'static {
    /// The type name iceoryx2 registers (`ctc::StateSample.v2`).
    const TYPE_NAME: &'static str;
}

// SAFETY: u64, u32 and f64 fields and arrays of them, no padding (the
// size assertions in sample.rs); statuses are u32 codes, not enums.
unsafe impl WireSample for StateSample {
    const TYPE_NAME: &'static str = "ctc::StateSample.v2";
}
// SAFETY: as above.
unsafe impl WireSample for CommandSample {
    const TYPE_NAME: &'static str = "ctc::CommandSample.v2";
}

/// Bytes of an attachment: magic, type tag, loop tag, sender id, key.
pub const ATTACHMENT_BYTES: usize = 4 + 8 + 8 + 16 + 16;
const MAGIC: [u8; 4] = *b"ctc3";

/// 64-bit FNV-1a.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        hash ^= *b as u64;
        hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
    }
    hash
}

/// What a sender puts beside every sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Attachment {
    /// `fnv1a` of the sample's type name.
    pub type_tag: u64,
    /// `fnv1a` of the loop's name and structure.
    pub loop_tag: u64,
    /// The sender's zenoh session id (as the sender says).
    pub sender: [u8; 16],
    /// A command's: its controller's handshake secret; a state's: zeros.
    pub key: [u8; 16],
}

impl Attachment {
    pub fn new<T: WireSample>(loop_tag: u64, sender: [u8; 16], key: [u8; 16]) -> Self {
        Attachment {
            type_tag: fnv1a(T::TYPE_NAME.as_bytes()),
            loop_tag,
            sender,
            key,
        }
    }

    pub fn to_bytes(self) -> [u8; ATTACHMENT_BYTES] {
        let mut out = [0u8; ATTACHMENT_BYTES];
        out[..4].copy_from_slice(&MAGIC);
        out[4..12].copy_from_slice(&self.type_tag.to_le_bytes());
        out[12..20].copy_from_slice(&self.loop_tag.to_le_bytes());
        out[20..36].copy_from_slice(&self.sender);
        out[36..].copy_from_slice(&self.key);
        out
    }

    pub fn parse(bytes: &[u8]) -> Option<Self> {
        if bytes.len() != ATTACHMENT_BYTES || bytes[..4] != MAGIC {
            return None;
        }
        let word = |r: std::ops::Range<usize>| {
            let mut w = [0u8; 8];
            w.copy_from_slice(&bytes[r]);
            u64::from_le_bytes(w)
        };
        let mut sender = [0u8; 16];
        sender.copy_from_slice(&bytes[20..36]);
        let mut key = [0u8; 16];
        key.copy_from_slice(&bytes[36..]);
        Some(Attachment {
            type_tag: word(4..12),
            loop_tag: word(12..20),
            sender,
            key,
        })
    }
}

/// The bytes of a sample as they go on the wire.
pub fn sample_bytes<T: WireSample>(sample: &T) -> &[u8] {
    // SAFETY: `WireSample` types have no padding, so all size_of::<T>()
    // bytes are initialised; the slice borrows `sample`.
    unsafe { std::slice::from_raw_parts(sample as *const T as *const u8, std::mem::size_of::<T>()) }
}

/// A sample read back from its bytes; None when the size is not `T`'s.
pub fn sample_from_bytes<T: WireSample>(bytes: &[u8]) -> Option<T> {
    if bytes.len() != std::mem::size_of::<T>() {
        return None;
    }
    // SAFETY: the length is T's size and every bit pattern is a valid T
    // (`WireSample`); read_unaligned because the buffer has no alignment.
    Some(unsafe { std::ptr::read_unaligned(bytes.as_ptr() as *const T) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sample_and_its_attachment_read_back_from_their_bytes() {
        let mut state = StateSample::EMPTY;
        state.seq = 41;
        state.t = 0.041;
        state.n = 3;
        state.q[2] = -1.25;
        let back: StateSample = sample_from_bytes(sample_bytes(&state)).expect("same size");
        assert_eq!(back.seq, 41);
        assert_eq!(back.q[2], -1.25);
        assert_eq!(sample_bytes(&back), sample_bytes(&state));
        // A command's bytes are not a state.
        assert!(sample_from_bytes::<StateSample>(sample_bytes(&CommandSample::EMPTY)).is_none());

        let a = Attachment::new::<StateSample>(7, [3; 16], [5; 16]);
        assert_eq!(Attachment::parse(&a.to_bytes()), Some(a));
        assert_ne!(
            a.type_tag,
            Attachment::new::<CommandSample>(7, [3; 16], [5; 16]).type_tag
        );
        let mut bad = a.to_bytes();
        bad[0] = b'x';
        assert_eq!(Attachment::parse(&bad), None);
        assert_eq!(Attachment::parse(&bad[..10]), None);
    }
}
