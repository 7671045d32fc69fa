//! The few MCAP record layouts the fault-tolerant scanner parses by hand.
//!
//! Why by hand: the `mcap` crate's readers stop at the first bad record, and the scanner must step
//! over damage, bound every length it is given by the bytes it has, and never allocate what a
//! flipped length field asks for. Only fixed layouts (record framing, chunk and message headers,
//! the footer) are parsed here; records with strings and maps go through `mcap::read::parse_record`
//! on a slice whose length is already checked.

pub(crate) use mcap::records::op;

/// The MCAP magic, at the start and the end of a file.
pub(crate) const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
/// Opcode (1) + record length (8).
pub(crate) const RECORD_HEAD: usize = 9;
/// A footer record: opcode, length, summary_start, summary_offset_start, summary_crc.
pub(crate) const FOOTER_RECORD: usize = RECORD_HEAD + 8 + 8 + 4;
/// Message header inside a message record body: channel_id, sequence, log_time, publish_time.
pub(crate) const MESSAGE_HEAD: usize = 2 + 4 + 8 + 8;
/// Bytes of a chunk record body before its records, for an uncompressed chunk.
pub(crate) const CHUNK_HEAD_UNCOMPRESSED: usize = 8 + 8 + 8 + 4 + 4 + 8;

/// Whether `op` may start a record: the spec's opcodes and the private range.
pub(crate) fn is_opcode(op: u8) -> bool {
    (op::HEADER..=op::DATA_END).contains(&op) || op >= 0x80
}

pub(crate) fn u16_at(b: &[u8], at: usize) -> Option<u16> {
    Some(u16::from_le_bytes(b.get(at..at + 2)?.try_into().ok()?))
}
pub(crate) fn u32_at(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?))
}
pub(crate) fn u64_at(b: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(b.get(at..at + 8)?.try_into().ok()?))
}

/// The header of a chunk record, and where its records start in the record body.
#[derive(Debug, Clone)]
pub(crate) struct ChunkHead {
    pub start_ns: u64,
    pub end_ns: u64,
    pub uncompressed_size: u64,
    pub crc: u32,
    pub compression: String,
    pub records_len: u64,
    /// Offset of the records inside the record body.
    pub records_at: usize,
}

/// Parses a chunk header from the start of a chunk record body (which may be cut short).
pub(crate) fn chunk_head(body: &[u8]) -> Option<ChunkHead> {
    let start_ns = u64_at(body, 0)?;
    let end_ns = u64_at(body, 8)?;
    let uncompressed_size = u64_at(body, 16)?;
    let crc = u32_at(body, 24)?;
    let name_len = u32_at(body, 28)? as usize;
    let name = body.get(32..32usize.checked_add(name_len)?)?;
    let compression = String::from_utf8(name.to_vec()).ok()?;
    let records_len = u64_at(body, 32 + name_len)?;
    Some(ChunkHead {
        start_ns,
        end_ns,
        uncompressed_size,
        crc,
        compression,
        records_len,
        records_at: 32 + name_len + 8,
    })
}

/// The header of a message record.
#[derive(Debug, Clone, Copy)]
pub(crate) struct MessageHead {
    pub channel_id: u16,
    pub log_time: u64,
}

pub(crate) fn message_head(body: &[u8]) -> Option<MessageHead> {
    if body.len() < MESSAGE_HEAD {
        return None;
    }
    Some(MessageHead {
        channel_id: u16_at(body, 0)?,
        log_time: u64_at(body, 6)?,
    })
}

/// One complete record found by [`walk`].
pub(crate) struct RawRecord<'a> {
    pub op: u8,
    pub body: &'a [u8],
}

/// Walks the complete records at the start of `buf`, calling `visit` for each, and returns the
/// length of the prefix they cover. Stops at the first record that is cut short or whose opcode is
/// not one `accept` allows, or when `visit` returns false.
pub(crate) fn walk(
    buf: &[u8],
    accept: impl Fn(u8) -> bool,
    mut visit: impl FnMut(RawRecord<'_>) -> bool,
) -> usize {
    let mut at = 0usize;
    loop {
        let Some(&op) = buf.get(at) else { return at };
        if !accept(op) {
            return at;
        }
        let Some(len) = u64_at(buf, at + 1) else { return at };
        let body_at = at + RECORD_HEAD;
        let Some(end) = usize::try_from(len).ok().and_then(|l| body_at.checked_add(l)) else {
            return at;
        };
        let Some(body) = buf.get(body_at..end) else {
            return at;
        };
        if !visit(RawRecord { op, body }) {
            return at;
        }
        at = end;
    }
}
