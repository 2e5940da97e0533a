//! TensorBoard event files: scalars as TFRecords of `Event` protos, the format TensorBoard's
//! own reader (`EventAccumulator`, `tf.data.TFRecordDataset`) reads.
//!
//! A record is `len: u64 LE | masked_crc32c(len): u32 LE | data | masked_crc32c(data): u32
//! LE`. The first event carries `file_version = "brain.Event:2"`; each scalar is an `Event {
//! wall_time (1: double), step (2: int64), summary (5: Summary { value (1): Value { tag (1):
//! string, simple_value (2: float) } }) }`. Only the protobuf fields written here are
//! encoded, by hand: five field kinds do not need a protobuf library.

/// One scalar of a TensorBoard plot.
#[derive(Clone, Debug, PartialEq)]
pub struct Scalar {
    pub tag: String,
    pub step: i64,
    /// Seconds (TensorBoard's "relative" axis is measured from the first event).
    pub wall_time: f64,
    pub value: f32,
}

/// CRC-32C as TFRecords mask it.
fn masked_crc(bytes: &[u8]) -> u32 {
    let crc = crc32c::crc32c(bytes);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

fn varint(mut v: u64, out: &mut Vec<u8>) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// A length-delimited field `field` holding `bytes`.
fn bytes_field(field: u32, bytes: &[u8], out: &mut Vec<u8>) {
    varint(u64::from(field << 3 | 2), out);
    varint(bytes.len() as u64, out);
    out.extend_from_slice(bytes);
}

fn event(wall_time: f64, step: i64, tail: impl FnOnce(&mut Vec<u8>)) -> Vec<u8> {
    let mut e = Vec::new();
    e.push(1 << 3 | 1); // wall_time: 64-bit
    e.extend_from_slice(&wall_time.to_le_bytes());
    if step != 0 {
        e.push(2 << 3); // step: varint (two's complement for a negative step)
        varint(step as u64, &mut e);
    }
    tail(&mut e);
    e
}

fn record(data: &[u8], out: &mut Vec<u8>) {
    let len = (data.len() as u64).to_le_bytes();
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc(data).to_le_bytes());
}

/// The bytes of an event file holding `scalars`, in order, after the file-version event
/// (at the first scalar's wall time).
pub fn encode(scalars: &[Scalar]) -> Vec<u8> {
    let mut out = Vec::new();
    let t0 = scalars.first().map_or(0.0, |s| s.wall_time);
    record(
        &event(t0, 0, |e| bytes_field(3, b"brain.Event:2", e)),
        &mut out,
    );
    for s in scalars {
        let mut value = Vec::new();
        bytes_field(1, s.tag.as_bytes(), &mut value);
        value.push(2 << 3 | 5); // simple_value: 32-bit
        value.extend_from_slice(&s.value.to_le_bytes());
        let mut summary = Vec::new();
        bytes_field(1, &value, &mut summary);
        record(
            &event(s.wall_time, s.step, |e| bytes_field(5, &summary, e)),
            &mut out,
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_crc_is_castagnolis_masked_as_tfrecords_do() {
        // CRC-32C("123456789") = 0xE3069283, the catalogue's check value
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        // masked: ((crc >> 15) | (crc << 17)) + 0xa282ead8, worked out by hand
        assert_eq!(masked_crc(b"123456789"), 0xc78a_b0e5);
    }

    #[test]
    fn varints_are_little_endian_base_128() {
        for (v, want) in [
            (0u64, vec![0u8]),
            (1, vec![1]),
            (127, vec![127]),
            (128, vec![0x80, 1]),
            (300, vec![0xac, 0x02]),
        ] {
            let mut out = Vec::new();
            varint(v, &mut out);
            assert_eq!(out, want, "{v}");
        }
    }

    #[test]
    fn a_scalar_event_has_the_proto_bytes_of_its_fields() {
        let bytes = encode(&[Scalar {
            tag: "a/b".into(),
            step: 3,
            wall_time: 2.5,
            value: 1.5,
        }]);
        // file-version record: 8 + 4 + (9 + 15) + 4 bytes
        let first = 8 + 4 + 24 + 4;
        let len = u64::from_le_bytes(bytes[first..first + 8].try_into().unwrap()) as usize;
        let data = &bytes[first + 12..first + 12 + len];
        let mut want = vec![0x09];
        want.extend_from_slice(&2.5f64.to_le_bytes());
        want.extend_from_slice(&[0x10, 3]); // step
                                            // summary (5) { value (1) { tag (1) "a/b", simple_value (2) 1.5f } }
        want.extend_from_slice(&[0x2a, 12, 0x0a, 10, 0x0a, 3, b'a', b'/', b'b', 0x15]);
        want.extend_from_slice(&1.5f32.to_le_bytes());
        assert_eq!(data, &want[..]);
        assert_eq!(bytes.len(), first + 12 + len + 4);
        let crc = u32::from_le_bytes(bytes[first + 12 + len..].try_into().unwrap());
        assert_eq!(crc, masked_crc(data));
    }
}
