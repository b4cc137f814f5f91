//! The framing every file of the project shares: an 8-byte magic, a format version (u16
//! LE), the body length (u64 LE), the body, and the CRC-32 of the body (u32 LE).

/// Why framed bytes were refused.
#[derive(Debug, PartialEq, Eq)]
pub enum FrameError {
    /// Not this kind of file.
    BadMagic,
    /// Another format version.
    Version { found: u16 },
    /// Truncated or damaged.
    Damaged(String),
}

/// `body` framed under `magic` and `version`.
pub fn frame(magic: &[u8; 8], version: u16, body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(body.len() + 22);
    out.extend_from_slice(magic);
    out.extend_from_slice(&version.to_le_bytes());
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(body);
    out.extend_from_slice(&crc32fast::hash(body).to_le_bytes());
    out
}

/// The body of framed `bytes`, checked against `magic`, `version`, length and checksum.
pub fn unframe<'a>(bytes: &'a [u8], magic: &[u8; 8], version: u16) -> Result<&'a [u8], FrameError> {
    if bytes.len() < 8 || &bytes[..8] != magic {
        return Err(FrameError::BadMagic);
    }
    if bytes.len() < 18 {
        return Err(FrameError::Damaged("header cut short".into()));
    }
    let found = u16::from_le_bytes([bytes[8], bytes[9]]);
    if found != version {
        return Err(FrameError::Version { found });
    }
    let mut len8 = [0u8; 8];
    len8.copy_from_slice(&bytes[10..18]);
    let len = u64::from_le_bytes(len8);
    let rest = &bytes[18..];
    if (rest.len() as u64) != len.saturating_add(4) {
        return Err(FrameError::Damaged(format!(
            "body should be {len} bytes plus checksum, file has {}",
            rest.len()
        )));
    }
    let (body, crc) = rest.split_at(len as usize);
    let crc = u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]);
    if crc32fast::hash(body) != crc {
        return Err(FrameError::Damaged("checksum mismatch".into()));
    }
    Ok(body)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_refusals() {
        let m = b"TESTFMT\0";
        let f = frame(m, 3, b"hello");
        assert_eq!(unframe(&f, m, 3), Ok(&b"hello"[..]));
        assert_eq!(unframe(&f, b"OTHERFMT", 3), Err(FrameError::BadMagic));
        assert_eq!(unframe(&f, m, 4), Err(FrameError::Version { found: 3 }));
        for cut in 8..f.len() {
            assert!(
                matches!(unframe(&f[..cut], m, 3), Err(FrameError::Damaged(_))),
                "{cut}"
            );
        }
        let mut g = f.clone();
        g[19] ^= 1;
        assert_eq!(
            unframe(&g, m, 3),
            Err(FrameError::Damaged("checksum mismatch".into()))
        );
    }
}
