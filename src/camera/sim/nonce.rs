//! The simulator's Digest nonces: random per process, one per challenge, each with its
//! use count and the highest nonce count (`nc`) accepted under it (see `auth`).

use std::collections::HashMap;
use std::hash::{BuildHasher, Hasher};
use std::time::Instant;

/// nonces remembered at most (the oldest are forgotten first)
const KEEP: usize = 256;

pub(super) struct NonceInfo {
    pub(super) issued: Instant,
    pub(super) uses: u64,
    /// highest nc accepted so far
    pub(super) max_nc: u64,
    serial: u64,
}

/// The Digest nonces issued by one simulator.
pub(crate) struct Nonces {
    pub(super) map: HashMap<String, NonceInfo>,
    serial: u64,
    keys: std::collections::hash_map::RandomState,
}

impl Nonces {
    pub(super) fn new() -> Nonces {
        Nonces { map: HashMap::new(), serial: 0, keys: std::collections::hash_map::RandomState::new() }
    }

    pub(super) fn issue(&mut self) -> String {
        self.serial += 1;
        let word = |k: u64| {
            let mut h = self.keys.build_hasher();
            h.write_u64(self.serial);
            h.write_u64(k);
            h.write_u128(
                std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default().as_nanos(),
            );
            h.finish()
        };
        let nonce = format!("{:016x}{:016x}", word(1), word(2));
        if self.map.len() >= KEEP {
            if let Some(old) = self.map.iter().min_by_key(|(_, v)| v.serial).map(|(k, _)| k.clone()) {
                self.map.remove(&old);
            }
        }
        self.map.insert(nonce.clone(), NonceInfo { issued: Instant::now(), uses: 0, max_nc: 0, serial: self.serial });
        nonce
    }
}
