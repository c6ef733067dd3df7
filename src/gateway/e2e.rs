//! End-to-end protection of the output frame, as AUTOSAR E2E profile 1 does it: a 4-bit alive
//! counter and a CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, final XOR 0xFF) over the data ID
//! (low byte, then high byte) followed by the protected bytes.

/// CRC-8/SAE-J1850 of `bytes`, continuing from `crc` (start with 0xFF, then XOR 0xFF).
fn crc8_j1850_update(mut crc: u8, bytes: &[u8]) -> u8 {
    for &b in bytes {
        crc ^= b;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 {
                (crc << 1) ^ 0x1D
            } else {
                crc << 1
            };
        }
    }
    crc
}

pub fn crc8_j1850(bytes: &[u8]) -> u8 {
    crc8_j1850_parts(&[bytes])
}

/// CRC-8/SAE-J1850 over several slices in a row.
pub fn crc8_j1850_parts(parts: &[&[u8]]) -> u8 {
    parts.iter().fold(0xFF, |crc, p| crc8_j1850_update(crc, p)) ^ 0xFF
}

/// The CRC of an output frame: data ID, then bytes 1..len (byte 0 holds the CRC).
pub fn frame_crc(data_id: u16, data: &[u8]) -> u8 {
    let crc = crc8_j1850_update(0xFF, &data_id.to_le_bytes());
    crc8_j1850_update(crc, &data[1..]) ^ 0xFF
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_value_of_the_catalogue() {
        // The CRC catalogue's check value for CRC-8/SAE-J1850.
        assert_eq!(crc8_j1850(b"123456789"), 0x4B);
    }

    #[test]
    fn any_single_bit_flip_changes_the_crc() {
        let data = [0u8, 0x35, 0xC8, 0x64, 0x19, 0x80, 0x12, 0x00];
        let crc = frame_crc(0x3A0, &data);
        for byte in 1..8 {
            for bit in 0..8 {
                let mut d = data;
                d[byte] ^= 1 << bit;
                assert_ne!(frame_crc(0x3A0, &d), crc);
            }
        }
        assert_ne!(frame_crc(0x3A1, &data), crc, "the data ID is protected too");
    }
}
