//! SHA-256, the content hash of the resumable pipeline: a checkpoint is keyed by the digest of
//! everything its result depends on, a cached image's features by its file's, and `inspecsub process`
//! records its stages' inputs and outputs by theirs. A cryptographic hash, not a fast 64-bit one, because a collision would silently reuse a stale
//! result. The hash itself is RustCrypto's `sha2`; this module only feeds it and writes hex.

use sha2::{Digest, Sha256};
use std::io::Read;
use std::path::Path;

fn hex(digest: &[u8]) -> String {
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// The digest of `bytes`, as 64 lowercase hex digits.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

/// The digest of a file's bytes, read in blocks.
pub fn file_sha256_hex(path: &Path) -> std::io::Result<String> {
    let mut file = std::fs::File::open(path)?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = file.read(&mut buf)?;
        if n == 0 {
            return Ok(hex(&h.finalize()));
        }
        h.update(&buf[..n]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// FIPS 180-4's examples, and a file read in blocks across the buffer's boundary.
    #[test]
    fn digests_match_the_standard_s_examples() {
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        assert_eq!(
            sha256_hex(b""),
            "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"
        );
        let million_a = vec![b'a'; 1_000_000];
        let want = "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0";
        assert_eq!(sha256_hex(&million_a), want);
        let path = std::env::temp_dir().join(format!("inspecsub-digest-{}", std::process::id()));
        std::fs::write(&path, &million_a).unwrap();
        let got = file_sha256_hex(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        assert_eq!(got, want);
    }
}
