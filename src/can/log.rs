//! The candump log format (`candump -l` / `-L`): read as `canplayer` reads it, written as
//! `candump -l` writes it.
//!
//! A line is `(SECONDS.FRACTION) IFACE FRAME [R|T]`. Everything `canplayer` accepts is
//! accepted: any number of fraction digits (6, or 9 with `candump -N`), interface names padded
//! with extra spaces, the `R`/`T` direction suffix of `candump -x`, CAN FD (`ID##F…`), remote
//! frames (`ID#R`, `ID#R7`), a raw DLC above 8 (`ID#…_9`…`_F`), error frames (the 0x20000000
//! flag on an 8-digit ID), `.` between data bytes, and CAN XL (`…#VCID:SDT:AF#…`, recognised
//! and reported, not decoded). Lines that do not start with `(` are not frames; `canplayer`
//! skips them, and so does this reader, but it says so.
//!
//! Parsing allocates nothing per line. The common line (`candump -l`'s: one space before each
//! field, a 3- or 8-digit ID, whole data bytes) is read in one pass without splitting it into
//! fields; any other line goes through the field splitter and the full frame parser, which
//! the fast path is tested and fuzzed against, so both accept and reject the same lines.
//! [`parse_common_line`] reads such a line straight from a reader's buffer, finding its end
//! on the way, with the timestamp, ID and data read eight bytes at a time; it is tested
//! against [`parse_line_into`] on the line cut at its end.
//! Writing takes the timestamp as whole microseconds, as
//! can-utils and socketcan's writer keep it, so a time is never rounded into the next second's
//! fraction.

use std::fmt;
use std::io::{self, Write};

/// The error-frame flag of a CAN ID.
pub const CAN_ERR_FLAG: u32 = 0x2000_0000;

/// What kind of frame a line holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameKind {
    Data,
    Remote,
    Error,
    Fd,
    Xl,
}

/// A frame from a log line.
#[derive(Clone, Copy)]
pub struct LogFrame {
    /// The CAN ID without flags.
    pub id: u32,
    pub extended: bool,
    pub kind: FrameKind,
    /// FD flags nibble (BRS = 1, ESI = 2, FDF = 4), 0 for classic frames.
    pub fd_flags: u8,
    /// DLC of a remote frame, or the raw DLC of a classic frame given with `_D`.
    pub dlc: u8,
    len: usize,
    data: [u8; 64],
}

impl LogFrame {
    /// An empty classic data frame with ID 0, for [`parse_line_into`] to fill.
    pub const EMPTY: LogFrame = LogFrame {
        id: 0,
        extended: false,
        kind: FrameKind::Data,
        fd_flags: 0,
        dlc: 0,
        len: 0,
        data: [0; 64],
    };

    pub fn data(&self) -> &[u8] {
        &self.data[..self.len]
    }
}

/// Frames are equal when all they hold is (the bytes past the length are not part of it).
impl PartialEq for LogFrame {
    fn eq(&self, other: &Self) -> bool {
        let fields = |f: &Self| (f.id, f.extended, f.kind, f.fd_flags, f.dlc);
        fields(self) == fields(other) && self.data() == other.data()
    }
}

impl fmt::Debug for LogFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("LogFrame")
            .field("id", &format_args!("0x{:X}", self.id))
            .field("extended", &self.extended)
            .field("kind", &self.kind)
            .field("data", &self.data())
            .finish()
    }
}

/// One parsed line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogRecord<'a> {
    /// Seconds, as written.
    pub time: f64,
    pub interface: &'a str,
    pub frame: LogFrame,
}

/// The outcome of one line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LogLine<'a> {
    Frame(LogRecord<'a>),
    /// Not a frame line (canplayer skips it too): blank, a comment, `DROPCOUNT: …`.
    NotAFrame,
}

/// Why a line that looks like a frame could not be read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum LogError {
    #[error("no ')' after the timestamp")]
    NoClosingParen,
    #[error("no interface name")]
    NoInterface,
    #[error("no frame after the interface")]
    NoFrame,
    #[error("unexpected text after the frame")]
    TrailingText,
    #[error("timestamp without a '.'")]
    TimestampWithoutDot,
    #[error("timestamp is not SECONDS.FRACTION")]
    TimestampNotDecimal,
    #[error("timestamp is not a number")]
    TimestampNotNumber,
    #[error("no '#' in the frame")]
    NoHash,
    #[error("bad CAN XL priority")]
    BadXlPriority,
    #[error("CAN ID must have 3 (standard) or 8 (extended) hex digits")]
    IdLength,
    #[error("CAN ID is not hexadecimal")]
    IdNotHex,
    #[error("extended CAN ID above 0x1FFFFFFF")]
    ExtendedIdTooHigh,
    #[error("standard CAN ID above 0x7FF")]
    StandardIdTooHigh,
    #[error("CAN FD frame without its flags digit")]
    FdWithoutFlags,
    #[error("an error frame cannot be a remote frame")]
    RemoteErrorFrame,
    #[error("remote frame DLC must be 0 to 8")]
    RemoteDlcTooHigh,
    #[error("remote frame DLC must be one digit")]
    RemoteDlcDigits,
    #[error("raw DLC after '_' must be 9 to F")]
    RawDlc,
    #[error("data is not pairs of hex digits")]
    DataNotHexPairs,
    #[error("too many data bytes for the frame type")]
    TooManyBytes,
    #[error("CAN FD length must be 0-8, 12, 16, 20, 24, 32, 48 or 64")]
    FdLength,
    #[error("a raw DLC above 8 needs 8 data bytes")]
    RawDlcWithoutEightBytes,
    #[error("interface name is not UTF-8")]
    InterfaceNotUtf8,
}

/// Parses one line of a candump log.
pub fn parse_line(line: &str) -> Result<LogLine<'_>, LogError> {
    parse_line_bytes(line.as_bytes())
}

/// Parses one line given as bytes, as [`parse_line`] does; for readers that split a buffer
/// into lines without making a `String` of each. The interface name must be UTF-8; nothing
/// else in a frame line may be anything but ASCII.
pub fn parse_line_bytes(line: &[u8]) -> Result<LogLine<'_>, LogError> {
    let mut frame = LogFrame::EMPTY;
    Ok(match parse_line_into(line, &mut frame)? {
        Some((time, interface)) => LogLine::Frame(LogRecord {
            time,
            interface: std::str::from_utf8(interface).map_err(|_| LogError::InterfaceNotUtf8)?,
            frame,
        }),
        None => LogLine::NotAFrame,
    })
}

/// [`parse_line_bytes`] with the frame written into `frame`, which a reader of many lines
/// keeps: a frame line gives its time and interface name (bytes that are UTF-8), any other
/// line None. Moving a 64-byte
/// payload out through `Result`s cost as much as parsing it (reloads of bytes just stored
/// stall the CPU), hence the out-parameter. On an error `frame` holds anything.
#[inline]
pub fn parse_line_into<'a>(
    line: &'a [u8],
    frame: &mut LogFrame,
) -> Result<Option<(f64, &'a [u8])>, LogError> {
    let line = line.trim_ascii_end_matches_newlines();
    if line.first() != Some(&b'(') {
        return Ok(None);
    }
    let (time, after_time) = match quick_time(line) {
        Some(quick) => quick,
        None => {
            let close = line
                .iter()
                .position(|&b| b == b')')
                .ok_or(LogError::NoClosingParen)?;
            (parse_time(&line[1..close])?, close + 1)
        }
    };
    let rest = &line[after_time..];
    // The common line has one space before each field and nothing after the frame: then the
    // frame is the rest of the line, not searched for its end, and a frame that
    // `quick_frame` reads has no whitespace in it (so no third field either). Anything else
    // is split into its fields below.
    if let Some((interface, frame_text)) = single_spaced(rest)
        && quick_frame(frame_text, frame)
    {
        check_interface(interface)?;
        return Ok(Some((time, interface)));
    }
    let mut fields = Fields(rest);
    let interface = fields.next().ok_or(LogError::NoInterface)?;
    let frame_text = fields.next().ok_or(LogError::NoFrame)?;
    match fields.next() {
        None | Some(b"R") | Some(b"T") => {}
        Some(_) => return Err(LogError::TrailingText),
    }
    if fields.next().is_some() {
        return Err(LogError::TrailingText);
    }
    if !quick_frame(frame_text, frame) {
        *frame = parse_frame_bytes(frame_text)?;
    }
    check_interface(interface)?;
    Ok(Some((time, interface)))
}

/// ` IFACE FRAME` with single spaces and no whitespace in `IFACE`: the interface and the
/// rest of the line. None for any other spacing.
#[inline(always)]
fn single_spaced(rest: &[u8]) -> Option<(&[u8], &[u8])> {
    let body = rest.strip_prefix(b" ")?;
    let end = body.iter().position(|b| b.is_ascii_whitespace())?;
    let frame_text = body[end..].strip_prefix(b" ")?;
    (end > 0 && !frame_text.is_empty()).then(|| (&body[..end], frame_text))
}

/// Checked here, handed on as bytes: comparing names needs no `str`.
#[inline(always)]
fn check_interface(interface: &[u8]) -> Result<(), LogError> {
    if !interface.is_ascii() {
        std::str::from_utf8(interface).map_err(|_| LogError::InterfaceNotUtf8)?;
    }
    Ok(())
}

trait TrimNewlines {
    fn trim_ascii_end_matches_newlines(&self) -> &Self;
}

impl TrimNewlines for [u8] {
    /// Drops every trailing `\r` and `\n` (what `str::trim_end_matches(['\r', '\n'])` does).
    fn trim_ascii_end_matches_newlines(&self) -> &[u8] {
        let end = self
            .iter()
            .rposition(|&b| b != b'\r' && b != b'\n')
            .map_or(0, |i| i + 1);
        &self[..end]
    }
}

/// The fields of a line split on ASCII whitespace, as `str::split_ascii_whitespace` splits.
struct Fields<'a>(&'a [u8]);

impl<'a> Iterator for Fields<'a> {
    type Item = &'a [u8];

    fn next(&mut self) -> Option<&'a [u8]> {
        let start = self.0.iter().position(|b| !b.is_ascii_whitespace())?;
        let rest = &self.0[start..];
        let end = rest
            .iter()
            .position(|b| b.is_ascii_whitespace())
            .unwrap_or(rest.len());
        self.0 = &rest[end..];
        Some(&rest[..end])
    }
}

/// The common timestamp, `(DIGITS.DIGITS)` with few enough digits, read in one pass: the
/// time and where the rest of the line starts. None for anything else, which [`parse_time`]
/// then reads or explains.
#[inline(always)]
fn quick_time(line: &[u8]) -> Option<(f64, usize)> {
    let mut mantissa = 0u64;
    let mut i = 1;
    let secs = digits(line, &mut i, &mut mantissa);
    if secs == 0 || line.get(i) != Some(&b'.') {
        return None;
    }
    i += 1;
    let frac = digits(line, &mut i, &mut mantissa);
    // 19 digits cannot wrap a u64; below 2^53 the division is exact as in `parse_time`.
    let fits = (1..=9).contains(&frac) && secs + frac <= 19 && mantissa <= 1 << 53;
    (fits && line.get(i) == Some(&b')'))
        .then(|| (mantissa as f64 / EXACT_POWERS_OF_TEN[frac], i + 1))
}

/// Appends the run of ASCII digits at `line[*i..]` to `mantissa` (wrapping; the caller counts
/// the digits) and moves `i` past it; the run's length. Eight bytes at a time where there
/// are eight (SWAR: a timestamp's 16 digits take three steps, not 16).
#[inline(always)]
fn digits(line: &[u8], i: &mut usize, mantissa: &mut u64) -> usize {
    const POWERS: [u64; 9] = [
        1,
        10,
        100,
        1_000,
        10_000,
        100_000,
        1_000_000,
        10_000_000,
        100_000_000,
    ];
    let start = *i;
    while let Some(chunk) = line.get(*i..*i + 8) {
        let mut chunk_bytes = [0; 8];
        chunk_bytes.copy_from_slice(chunk);
        // Each byte minus '0' (by XOR: a digit is 0x30..0x39); a byte is not a digit when
        // that is above 9 (+0x76 sets its top bit) or has its top bit already. A carry only
        // goes into later bytes, so the first non-digit is found right.
        let v = u64::from_le_bytes(chunk_bytes) ^ 0x3030_3030_3030_3030;
        let not_digit = (v.wrapping_add(0x7676_7676_7676_7676) | v) & 0x8080_8080_8080_8080;
        let n = (not_digit.trailing_zeros() / 8) as usize;
        if n == 0 {
            break;
        }
        // The n digits to the top bytes, zeros (leading zero digits) below them.
        let v = if n == 8 { v } else { v << (64 - 8 * n) };
        *mantissa = mantissa
            .wrapping_mul(POWERS[n])
            .wrapping_add(eight_digits(v));
        *i += n;
        if n < 8 {
            return *i - start;
        }
    }
    while let Some(&b) = line.get(*i).filter(|b| b.is_ascii_digit()) {
        *mantissa = mantissa.wrapping_mul(10).wrapping_add(u64::from(b - b'0'));
        *i += 1;
    }
    *i - start
}

/// The value of eight digits, one a byte (0..=9), the first in the lowest byte: pairs, then
/// fours, then all eight, by multiply-and-shift (as simdjson reads eight digits).
#[inline(always)]
fn eight_digits(v: u64) -> u64 {
    let v = (v.wrapping_mul(10) + (v >> 8)) & 0x00FF_00FF_00FF_00FF;
    let v = (v.wrapping_mul(100) + (v >> 16)) & 0x0000_FFFF_0000_FFFF;
    (v.wrapping_mul(10_000) + (v >> 32)) & 0xFFFF_FFFF
}

/// The common frame, `ID#DATA` of a classic data frame with a 3- or 8-digit ID and up to 8
/// bytes, read in one pass into `frame`. False for anything else, which
/// [`parse_frame_bytes`] then reads or explains.
#[inline(always)]
fn quick_frame(text: &[u8], frame: &mut LogFrame) -> bool {
    let (extended, id_len) = match (text.get(3), text.get(8)) {
        (Some(b'#'), _) => (false, 3),
        (_, Some(b'#')) => (true, 8),
        _ => return false,
    };
    let Some(id) = parse_hex_u32(&text[..id_len]) else {
        return false;
    };
    // The error flag, and anything too high, go the long way.
    if id > if extended { 0x1FFF_FFFF } else { 0x7FF } {
        return false;
    }
    let payload = &text[id_len + 1..];
    if !payload.len().is_multiple_of(2) || payload.len() > 16 {
        return false;
    }
    if let Ok(chars) = <&[u8; 16]>::try_from(payload) {
        let (first, second) = text_words(chars);
        if not_hex(first) | not_hex(second) != 0 {
            return false;
        }
        store_payload(hex_pairs(first) | (hex_pairs(second) << 32), frame);
    } else {
        for (byte, pair) in frame.data.iter_mut().zip(payload.chunks_exact(2)) {
            let (hi, lo) = (HEX[usize::from(pair[0])], HEX[usize::from(pair[1])]);
            if hi | lo > 0xF {
                return false;
            }
            *byte = (hi << 4) | lo;
        }
    }
    frame.id = id;
    frame.extended = extended;
    frame.kind = FrameKind::Data;
    frame.fd_flags = 0;
    frame.len = payload.len() / 2;
    frame.dlc = frame.len as u8;
    true
}

/// The common line at the start of `buf`, its end found on the way: `(SECONDS.FRACTION)
/// IFACE ID#DATA` and a `\n`, one space before each field, an ASCII interface name of up to
/// 7 bytes, a 3- or 8-digit ID and up to 8 whole data bytes. Gives the line's length without
/// its `\n`, its time and interface, and the frame in `frame`, only for a line that
/// [`parse_line_into`] reads the same way (its one-pass path); None for anything else,
/// including a line whose end is not in `buf` or that is too close to the end of `buf` for
/// the word reads: then find the line's end and call [`parse_line_into`].
///
/// The data is checked (whole hex bytes) whatever the ID, but decoded into `frame` only for
/// an ID in `decode`; for any other `frame`'s data is zeros of the data's length, as a
/// reader that skips the frame has no use for its bytes.
///
/// The point is that a replay need not search for each line's end before parsing it: the
/// end is where the data's hex digits stop, which checking them finds anyway (the search
/// cost about 80 instructions a line).
#[inline(always)]
pub fn parse_common_line<'a>(
    buf: &'a [u8],
    frame: &mut LogFrame,
    decode: &IdSet,
) -> Option<(usize, f64, &'a [u8])> {
    const ONES: u64 = 0x0101_0101_0101_0101;
    if buf.first() != Some(&b'(') {
        return None;
    }
    let (time, after_time) = match candump_time(buf) {
        Some(time) => (time, CANDUMP_TIME_LEN),
        None => quick_time(buf)?,
    };
    if buf.get(after_time) != Some(&b' ') {
        return None;
    }
    let name_start = after_time + 1;
    let name_word = u64::from_le_bytes(*buf.get(name_start..name_start + 8)?.first_chunk()?);
    // A byte at or below ' ' (whitespace, controls) or above 0x7F ends the name here: the
    // name is ASCII without whitespace when the byte that ends it is the one space.
    let ends_name = (!((name_word & (0x7F * ONES)) + 0x5F * ONES) | name_word) & (0x80 * ONES);
    let name_len = (ends_name.trailing_zeros() / 8) as usize;
    if name_len == 0 || name_len == 8 || buf[name_start + name_len] != b' ' {
        return None;
    }
    let interface = &buf[name_start..name_start + name_len];
    let id_start = name_start + name_len + 1;
    let (extended, id_len) = match (buf.get(id_start + 3), buf.get(id_start + 8)) {
        (Some(b'#'), _) => (false, 3),
        (_, Some(b'#')) => (true, 8),
        _ => return None,
    };
    let id = if extended {
        // Eight digits as one word.
        let id_word = u64::from_le_bytes(*buf.get(id_start..id_start + 8)?.first_chunk()?);
        if not_hex(id_word) != 0 {
            return None;
        }
        (hex_pairs(id_word) as u32).swap_bytes()
    } else {
        // Three digits by the table: fewer steps than a word's.
        let digits: &[u8; 3] = buf.get(id_start..id_start + 3)?.try_into().ok()?;
        let [a, b, c] = digits.map(|d| HEX[usize::from(d)]);
        if a | b | c > 0xF {
            return None;
        }
        (u32::from(a) << 8) | (u32::from(b) << 4) | u32::from(c)
    };
    if id > if extended { 0x1FFF_FFFF } else { 0x7FF } {
        return None;
    }
    // Sixteen bytes from the data on, and the one after: the data ends at the first byte
    // that is not a hex digit, which must be the line's `\n`, after whole bytes.
    let data_start = id_start + id_len + 1;
    let window: &[u8; 17] = buf.get(data_start..data_start + 17)?.try_into().ok()?;
    let (first, second) = text_words(window.first_chunk()?);
    let (bad_first, bad_second) = (not_hex(first), not_hex(second));
    let digits: u32 = if bad_first != 0 {
        bad_first.trailing_zeros() / 8
    } else if bad_second != 0 {
        8 + bad_second.trailing_zeros() / 8
    } else {
        16
    };
    let digits = digits as usize;
    if window[digits] != b'\n' || !digits.is_multiple_of(2) {
        return None;
    }
    let len = digits / 2;
    let bytes = if !decode.contains(id, extended) {
        0
    } else if len == 8 {
        hex_pairs(first) | (hex_pairs(second) << 32)
    } else {
        // The bytes past the data are of the next line: zeros instead.
        (hex_pairs(first) | (hex_pairs(second) << 32)) & ((1 << (8 * len)) - 1)
    };
    store_payload(bytes, frame);
    frame.id = id;
    frame.extended = extended;
    frame.kind = FrameKind::Data;
    frame.fd_flags = 0;
    frame.len = len;
    frame.dlc = len as u8;
    Some((data_start + digits, time, interface))
}

/// A set of CAN IDs (the frames whose data a reader wants): a bit per standard ID, a short
/// list of extended ones.
#[derive(Debug, Clone, Default)]
pub struct IdSet {
    standard: [u64; 32],
    extended: Vec<u32>,
}

impl IdSet {
    /// The set of these (id, extended) pairs; standard IDs above 0x7FF are left out (no
    /// frame has one).
    pub fn new(ids: impl IntoIterator<Item = (u32, bool)>) -> Self {
        let mut set = IdSet::default();
        for (id, extended) in ids {
            if extended {
                set.extended.push(id);
            } else if id <= 0x7FF {
                set.standard[id as usize / 64] |= 1 << (id % 64);
            }
        }
        set
    }

    #[inline(always)]
    pub fn contains(&self, id: u32, extended: bool) -> bool {
        if extended {
            self.extended.contains(&id)
        } else {
            let word = self.standard.get(id as usize / 64).copied().unwrap_or(0);
            word & (1 << (id % 64)) != 0
        }
    }
}

/// The length of `(SECONDS.MICROS)` as `candump -l` writes it: ten digits, six digits.
const CANDUMP_TIME_LEN: usize = 19;

/// The timestamp `candump -l` writes, `(DDDDDDDDDD.DDDDDD)`, at the start of `buf`: its 16
/// digits as two words of eight, checked and read each in a few steps. None for any other
/// (or a mantissa above 2^53), which [`quick_time`] then reads; the same value as it gives.
#[inline(always)]
fn candump_time(buf: &[u8]) -> Option<f64> {
    const ONES: u64 = 0x0101_0101_0101_0101;
    let text: &[u8; CANDUMP_TIME_LEN] = buf.get(..CANDUMP_TIME_LEN)?.try_into().ok()?;
    if text[11] != b'.' || text[18] != b')' {
        return None;
    }
    let word = |at: usize| u64::from_le_bytes(*text[at..].first_chunk().unwrap_or(&[0; 8]));
    // The seconds' first eight digits; then their last two and the six of the fraction
    // (bytes 9-10, then 12-17: the second read shifted past the '.').
    let high = word(1) ^ (0x30 * ONES);
    let low = ((word(9) & 0xFFFF) | ((word(11) >> 8) << 16)) ^ (0x30 * ONES);
    // Each byte is a digit when it is 0..=9 now: +0x76 on the low 7 bits (no carry out of
    // a byte) sets the top bit of anything above; the top bit itself is not ASCII.
    let not_digit = |v: u64| (((v & (0x7F * ONES)) + 0x76 * ONES) | v) & (0x80 * ONES);
    if not_digit(high) | not_digit(low) != 0 {
        return None;
    }
    let mantissa = eight_digits(high) * 100_000_000 + eight_digits(low);
    (mantissa <= 1 << 53).then(|| mantissa as f64 / EXACT_POWERS_OF_TEN[6])
}

/// Sixteen bytes of text as two words, the first byte lowest in each.
#[inline(always)]
fn text_words(chars: &[u8; 16]) -> (u64, u64) {
    let (first, second) = chars.split_at(8);
    let word = |half: &[u8]| u64::from_le_bytes(half.try_into().unwrap_or([0; 8]));
    (word(first), word(second))
}

/// For each byte of `text` (eight bytes, the first lowest), 0x80 where it is not a hex digit
/// (SWAR: the data's sixteen digits take a few steps, not sixteen table lookups).
#[inline(always)]
fn not_hex(text: u64) -> u64 {
    const ONES: u64 = 0x0101_0101_0101_0101;
    // On the low 7 bits no sum below carries into the next byte; the top bit (not ASCII)
    // is added at the end. A digit is 0..=9 after XOR with '0' (+0x76 sets the top bit of
    // anything above 9); a letter a-f or A-F is 1..=6 once folded to lower case and XORed
    // with 0x60 (+0x7F sets the top bit of anything from 1, +0x79 of anything from 7).
    let low = text & (0x7F * ONES);
    let not_digit = (low ^ (0x30 * ONES)) + 0x76 * ONES;
    let letter = (low | (0x20 * ONES)) ^ (0x60 * ONES);
    let not_letter = !(letter + 0x7F * ONES) | (letter + 0x79 * ONES);
    (text | (not_digit & not_letter)) & (0x80 * ONES)
}

/// The four bytes that eight hex digits (checked by [`not_hex`]) spell, the first pair in
/// the lowest byte.
#[inline(always)]
fn hex_pairs(text: u64) -> u64 {
    const ONES: u64 = 0x0101_0101_0101_0101;
    // A digit's value is its low nibble; a letter's (bit 6 set) its low nibble plus 9.
    let nibbles = (text & (0x0F * ONES)) + ((text >> 6) & ONES) * 9;
    let pairs = ((nibbles << 4) | (nibbles >> 8)) & 0x00FF_00FF_00FF_00FF;
    let pairs = (pairs | (pairs >> 8)) & 0x0000_FFFF_0000_FFFF;
    (pairs | (pairs >> 16)) & 0xFFFF_FFFF
}

/// Eight payload bytes, the first lowest, into the frame's data.
#[inline(always)]
fn store_payload(bytes: u64, frame: &mut LogFrame) {
    if let Some(first) = frame.data.first_chunk_mut::<8>() {
        *first = bytes.to_le_bytes();
    }
}

/// Powers of ten that an `f64` holds exactly.
const EXACT_POWERS_OF_TEN: [f64; 10] = [1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9];

fn parse_time(text: &[u8]) -> Result<f64, LogError> {
    let dot = text
        .iter()
        .position(|&b| b == b'.')
        .ok_or(LogError::TimestampWithoutDot)?;
    let (secs, frac) = (&text[..dot], &text[dot + 1..]);
    let digits = |s: &[u8]| !s.is_empty() && s.iter().all(|b| b.is_ascii_digit());
    if !digits(secs) || !digits(frac) || frac.len() > 9 {
        return Err(LogError::TimestampNotDecimal);
    }
    // All the digits as one integer over a power of ten: when the integer is below 2^53 both
    // are exact and the one correctly rounded division gives what `str::parse` gives (the
    // fast path of Clinger's algorithm), with no second pass over the text.
    let mantissa = secs.iter().chain(frac).try_fold(0u64, |n, &d| {
        n.checked_mul(10)?.checked_add(u64::from(d - b'0'))
    });
    match mantissa {
        Some(n) if n <= 1 << 53 => Ok(n as f64 / EXACT_POWERS_OF_TEN[frac.len()]),
        _ => std::str::from_utf8(text)
            .ok()
            .and_then(|t| t.parse::<f64>().ok())
            .ok_or(LogError::TimestampNotNumber),
    }
}

/// The value of each hex digit, `NOT_HEX` for every other byte.
const HEX: [u8; 256] = {
    let mut t = [NOT_HEX; 256];
    let mut i = 0;
    while i < 10 {
        t[b'0' as usize + i] = i as u8;
        i += 1;
    }
    let mut i = 0;
    while i < 6 {
        t[b'a' as usize + i] = 10 + i as u8;
        t[b'A' as usize + i] = 10 + i as u8;
        i += 1;
    }
    t
};
const NOT_HEX: u8 = 0xFF;

fn hex_nibble(b: u8) -> Option<u8> {
    let v = HEX[usize::from(b)];
    (v != NOT_HEX).then_some(v)
}

fn parse_hex_u32(s: &[u8]) -> Option<u32> {
    if s.is_empty() || s.len() > 8 {
        return None;
    }
    s.iter()
        .try_fold(0u32, |acc, &b| Some((acc << 4) | u32::from(hex_nibble(b)?)))
}

/// The frame part, as can-utils' `parse_canframe` reads it.
pub fn parse_frame(text: &str) -> Result<LogFrame, LogError> {
    parse_frame_bytes(text.as_bytes())
}

fn parse_frame_bytes(text: &[u8]) -> Result<LogFrame, LogError> {
    let hash = text
        .iter()
        .position(|&b| b == b'#')
        .ok_or(LogError::NoHash)?;
    let id_text = &text[..hash];
    let rest = &text[hash + 1..];
    // CAN XL: PRIO#VCID:SDT:AF#DATA (the ID part is a 3-digit priority).
    if rest.contains(&b':') {
        return Ok(LogFrame {
            id: parse_hex_u32(id_text).ok_or(LogError::BadXlPriority)?,
            extended: false,
            kind: FrameKind::Xl,
            fd_flags: 0,
            dlc: 0,
            len: 0,
            data: [0; 64],
        });
    }
    let extended = match id_text.len() {
        3 => false,
        8 => true,
        _ => {
            return Err(LogError::IdLength);
        }
    };
    let raw_id = parse_hex_u32(id_text).ok_or(LogError::IdNotHex)?;
    let mut frame = LogFrame {
        id: raw_id,
        extended,
        kind: FrameKind::Data,
        fd_flags: 0,
        dlc: 0,
        len: 0,
        data: [0; 64],
    };
    if extended {
        if raw_id & CAN_ERR_FLAG != 0 {
            frame.kind = FrameKind::Error;
            frame.id = raw_id & 0x1FFF_FFFF;
        } else if raw_id > 0x1FFF_FFFF {
            return Err(LogError::ExtendedIdTooHigh);
        }
    } else if raw_id > 0x7FF {
        return Err(LogError::StandardIdTooHigh);
    }
    let (payload, max_len) = if let Some(fd) = rest.strip_prefix(b"#") {
        let flags = fd.first().and_then(|&b| hex_nibble(b));
        let flags = flags.ok_or(LogError::FdWithoutFlags)?;
        frame.kind = FrameKind::Fd;
        frame.fd_flags = flags;
        (&fd[1..], 64)
    } else if let Some(remote) = rest.strip_prefix(b"R").or_else(|| rest.strip_prefix(b"r")) {
        if frame.kind == FrameKind::Error {
            return Err(LogError::RemoteErrorFrame);
        }
        frame.kind = FrameKind::Remote;
        frame.dlc = match remote {
            [] => 0,
            [d] => hex_nibble(*d)
                .filter(|&d| d <= 8)
                .ok_or(LogError::RemoteDlcTooHigh)?,
            _ => return Err(LogError::RemoteDlcDigits),
        };
        return Ok(frame);
    } else {
        (rest, 8)
    };
    // Classic frames may end in _D, a raw DLC 9..F for an 8-byte payload.
    let underscore = payload.iter().rposition(|&b| b == b'_');
    let (payload, raw_dlc) = match underscore {
        Some(u) if frame.kind != FrameKind::Fd => {
            let dlc = match &payload[u + 1..] {
                [b] => hex_nibble(*b).filter(|&v| v > 8),
                _ => None,
            };
            (&payload[..u], Some(dlc.ok_or(LogError::RawDlc)?))
        }
        _ => (payload, None),
    };
    let mut i = 0;
    while i < payload.len() {
        if payload[i] == b'.' {
            i += 1;
            continue;
        }
        let hi = HEX[usize::from(payload[i])];
        let lo = payload.get(i + 1).map_or(NOT_HEX, |&b| HEX[usize::from(b)]);
        if hi == NOT_HEX || lo == NOT_HEX {
            return Err(LogError::DataNotHexPairs);
        }
        if frame.len == max_len {
            return Err(LogError::TooManyBytes);
        }
        frame.data[frame.len] = (hi << 4) | lo;
        frame.len += 1;
        i += 2;
    }
    if frame.kind == FrameKind::Fd && !matches!(frame.len, 0..=8 | 12 | 16 | 20 | 24 | 32 | 48 | 64)
    {
        return Err(LogError::FdLength);
    }
    if let Some(dlc) = raw_dlc {
        if frame.len != 8 {
            return Err(LogError::RawDlcWithoutEightBytes);
        }
        frame.dlc = dlc;
    } else {
        frame.dlc = frame.len.min(8) as u8;
    }
    Ok(frame)
}

/// What a reader of a whole log saw; the counts add up to `lines`.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct LogCounts {
    pub lines: u64,
    /// Frames of a mapped message, decoded.
    pub decoded: u64,
    /// Well-formed lines not used: unmapped IDs, remote, error and XL frames, non-frame lines.
    pub ignored: u64,
    /// Lines that look like frames but are malformed, or frames of a mapped ID that do not fit
    /// its message (wrong length).
    pub rejected: u64,
    /// The first few rejections: (line number, reason).
    pub first_rejections: Vec<(u64, String)>,
}

impl LogCounts {
    pub const KEPT_REJECTIONS: usize = 5;

    /// Counts a rejected line; the reason is formatted only for the first few.
    pub fn reject(&mut self, line: u64, reason: impl fmt::Display) {
        self.rejected += 1;
        if self.first_rejections.len() < Self::KEPT_REJECTIONS {
            self.first_rejections.push((line, reason.to_string()));
        }
    }

    pub fn add_up(&self) -> bool {
        self.decoded + self.ignored + self.rejected == self.lines
    }
}

/// Seconds as whole microseconds, the resolution of a `candump -l` line (negative: 0).
pub fn micros(seconds: f64) -> u64 {
    (seconds * 1e6).round() as u64
}

/// Writes one classic or FD-length data frame as a `candump -l` line:
/// `(SECONDS.MICROS) IFACE ID#DATA`.
pub fn write_frame(
    out: &mut impl Write,
    micros: u64,
    iface: &str,
    id: u32,
    extended: bool,
    data: &[u8],
) -> io::Result<()> {
    let (secs, fraction) = (micros / 1_000_000, micros % 1_000_000);
    if extended {
        write!(out, "({secs:010}.{fraction:06}) {iface} {id:08X}#")?;
    } else {
        write!(out, "({secs:010}.{fraction:06}) {iface} {id:03X}#")?;
    }
    for b in data {
        write!(out, "{b:02X}")?;
    }
    writeln!(out)
}

/// The first, `str`-based parser, kept as the reference the fast one is checked against (unit
/// tests here, the `log_line` fuzz target and its regression corpus).
#[cfg(any(test, feature = "fuzzing"))]
pub mod reference {
    use super::{CAN_ERR_FLAG, FrameKind, LogError, LogFrame, LogLine, LogRecord};

    /// Parses one line of a candump log.
    pub fn parse_line(line: &str) -> Result<LogLine<'_>, LogError> {
        let line = line.trim_end_matches(['\r', '\n']);
        if !line.starts_with('(') {
            return Ok(LogLine::NotAFrame);
        }
        let close = line.find(')').ok_or(LogError::NoClosingParen)?;
        let time = parse_time(&line[1..close])?;
        let mut fields = line[close + 1..].split_ascii_whitespace();
        let interface = fields.next().ok_or(LogError::NoInterface)?;
        let frame_text = fields.next().ok_or(LogError::NoFrame)?;
        match fields.next() {
            None | Some("R") | Some("T") => {}
            Some(_) => return Err(LogError::TrailingText),
        }
        if fields.next().is_some() {
            return Err(LogError::TrailingText);
        }
        Ok(LogLine::Frame(LogRecord {
            time,
            interface,
            frame: parse_frame(frame_text)?,
        }))
    }

    fn parse_time(text: &str) -> Result<f64, LogError> {
        let (secs, frac) = text.split_once('.').ok_or(LogError::TimestampWithoutDot)?;
        let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
        if !digits(secs) || !digits(frac) || frac.len() > 9 {
            return Err(LogError::TimestampNotDecimal);
        }
        text.parse::<f64>()
            .map_err(|_| LogError::TimestampNotNumber)
    }

    fn hex_nibble(b: u8) -> Option<u8> {
        match b {
            b'0'..=b'9' => Some(b - b'0'),
            b'a'..=b'f' => Some(b - b'a' + 10),
            b'A'..=b'F' => Some(b - b'A' + 10),
            _ => None,
        }
    }

    fn parse_hex_u32(s: &str) -> Option<u32> {
        if s.is_empty() || s.len() > 8 {
            return None;
        }
        s.bytes()
            .try_fold(0u32, |acc, b| Some((acc << 4) | u32::from(hex_nibble(b)?)))
    }

    /// The frame part, as can-utils' `parse_canframe` reads it.
    pub fn parse_frame(text: &str) -> Result<LogFrame, LogError> {
        let hash = text.find('#').ok_or(LogError::NoHash)?;
        let id_text = &text[..hash];
        let rest = &text[hash + 1..];
        // CAN XL: PRIO#VCID:SDT:AF#DATA (the ID part is a 3-digit priority).
        if rest.contains(':') {
            return Ok(LogFrame {
                id: parse_hex_u32(id_text).ok_or(LogError::BadXlPriority)?,
                extended: false,
                kind: FrameKind::Xl,
                fd_flags: 0,
                dlc: 0,
                len: 0,
                data: [0; 64],
            });
        }
        let extended = match id_text.len() {
            3 => false,
            8 => true,
            _ => {
                return Err(LogError::IdLength);
            }
        };
        let raw_id = parse_hex_u32(id_text).ok_or(LogError::IdNotHex)?;
        let mut frame = LogFrame {
            id: raw_id,
            extended,
            kind: FrameKind::Data,
            fd_flags: 0,
            dlc: 0,
            len: 0,
            data: [0; 64],
        };
        if extended {
            if raw_id & CAN_ERR_FLAG != 0 {
                frame.kind = FrameKind::Error;
                frame.id = raw_id & 0x1FFF_FFFF;
            } else if raw_id > 0x1FFF_FFFF {
                return Err(LogError::ExtendedIdTooHigh);
            }
        } else if raw_id > 0x7FF {
            return Err(LogError::StandardIdTooHigh);
        }
        let (payload, max_len) = if let Some(fd) = rest.strip_prefix('#') {
            let flags = fd.as_bytes().first().and_then(|&b| hex_nibble(b));
            let flags = flags.ok_or(LogError::FdWithoutFlags)?;
            frame.kind = FrameKind::Fd;
            frame.fd_flags = flags;
            (&fd[1..], 64)
        } else if let Some(remote) = rest.strip_prefix(['R', 'r']) {
            if frame.kind == FrameKind::Error {
                return Err(LogError::RemoteErrorFrame);
            }
            frame.kind = FrameKind::Remote;
            frame.dlc = match remote.as_bytes() {
                [] => 0,
                [d] => hex_nibble(*d)
                    .filter(|&d| d <= 8)
                    .ok_or(LogError::RemoteDlcTooHigh)?,
                _ => return Err(LogError::RemoteDlcDigits),
            };
            return Ok(frame);
        } else {
            (rest, 8)
        };
        // Classic frames may end in _D, a raw DLC 9..F for an 8-byte payload.
        let (payload, raw_dlc) = match payload.rsplit_once('_') {
            Some((p, d)) if frame.kind != FrameKind::Fd => {
                let dlc = match d.as_bytes() {
                    [b] => hex_nibble(*b).filter(|&v| v > 8),
                    _ => None,
                };
                (p, Some(dlc.ok_or(LogError::RawDlc)?))
            }
            _ => (payload, None),
        };
        let bytes = payload.as_bytes();
        let mut i = 0;
        while i < bytes.len() {
            if bytes[i] == b'.' {
                i += 1;
                continue;
            }
            let (hi, lo) = match (
                hex_nibble(bytes[i]),
                bytes.get(i + 1).copied().and_then(hex_nibble),
            ) {
                (Some(h), Some(l)) => (h, l),
                _ => return Err(LogError::DataNotHexPairs),
            };
            if frame.len == max_len {
                return Err(LogError::TooManyBytes);
            }
            frame.data[frame.len] = (hi << 4) | lo;
            frame.len += 1;
            i += 2;
        }
        if frame.kind == FrameKind::Fd
            && !matches!(frame.len, 0..=8 | 12 | 16 | 20 | 24 | 32 | 48 | 64)
        {
            return Err(LogError::FdLength);
        }
        if let Some(dlc) = raw_dlc {
            if frame.len != 8 {
                return Err(LogError::RawDlcWithoutEightBytes);
            }
            frame.dlc = dlc;
        } else {
            frame.dlc = frame.len.min(8) as u8;
        }
        Ok(frame)
    }
}

/// `parse_common_line` on `buf`, which starts with `line` (and its `\n`, and what follows):
/// when it reads the line, it finds its end, leaves a skipped frame's data zero, and reads
/// what `parse_line_into` reads, decoded. Whether it read the line; panics where they differ.
/// The check of the unit tests and of the `log_line` fuzz target.
#[doc(hidden)]
pub fn common_line_agrees(line: &[u8], buf: &[u8]) -> bool {
    // Not decoded first: the line read, its data zeros.
    let mut skipped = LogFrame::EMPTY;
    skipped.data = [0xAA; 64];
    let Some((len, time, interface)) = parse_common_line(buf, &mut skipped, &IdSet::new([])) else {
        return false;
    };
    assert_eq!(len, line.len(), "{:?}", String::from_utf8_lossy(line));
    assert_eq!(skipped.data[..8], [0; 8]);
    let mut fast = LogFrame::EMPTY;
    let decode = IdSet::new([(skipped.id, skipped.extended)]);
    let head = parse_common_line(buf, &mut fast, &decode);
    assert_eq!(head, Some((len, time, interface)));
    assert_eq!(
        skipped,
        LogFrame {
            data: skipped.data,
            ..fast
        }
    );
    assert_eq!(&skipped.data[..fast.len], vec![0; fast.len]);
    let mut reference = LogFrame::EMPTY;
    let head = parse_line_into(line, &mut reference);
    assert_eq!(
        head,
        Ok(Some((time, interface))),
        "{:?}",
        String::from_utf8_lossy(line)
    );
    assert_eq!(fast, reference, "{:?}", String::from_utf8_lossy(line));
    assert!(
        fast.data[fast.len..].iter().all(|&b| b == 0),
        "zeros past the data"
    );
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(line: &str) -> LogRecord<'_> {
        match parse_line(line).unwrap() {
            LogLine::Frame(r) => r,
            LogLine::NotAFrame => panic!("not a frame: {line}"),
        }
    }

    #[test]
    fn reads_what_candump_writes() {
        let r = frame("(1436509052.249713) vcan0 044#2A366C2BBA");
        assert_eq!(r.interface, "vcan0");
        assert!((r.time - 1436509052.249713).abs() < 1e-6);
        assert_eq!((r.frame.id, r.frame.extended), (0x44, false));
        assert_eq!(r.frame.data(), &[0x2A, 0x36, 0x6C, 0x2B, 0xBA]);
        // Nine fraction digits, padded interface name, direction suffix.
        let r = frame("(1436509052.249713123)   can1 12345678#DEADBEEF R");
        assert_eq!((r.frame.id, r.frame.extended), (0x1234_5678, true));
        assert_eq!(r.interface, "can1");
    }

    #[test]
    fn fd_remote_error_rawdlc_xl() {
        let r = frame("(0.000001) vcan1 1A0##5000102030405060708090A0B");
        assert_eq!(r.frame.kind, FrameKind::Fd);
        assert_eq!(r.frame.fd_flags, 5);
        assert_eq!(r.frame.data().len(), 12);
        let r = frame("(0.000001) vcan0 123#R7");
        assert_eq!((r.frame.kind, r.frame.dlc), (FrameKind::Remote, 7));
        let r = frame("(0.000001) vcan0 20000080#0000000000000000");
        assert_eq!(r.frame.kind, FrameKind::Error);
        let r = frame("(0.000001) vcan0 123#1122334455667788_C");
        assert_eq!(r.frame.dlc, 0xC);
        let r = frame("(0.000001) vcan0 45123#81:00:12345678#11223344");
        assert_eq!(r.frame.kind, FrameKind::Xl);
        let r = frame("(0.000001) vcan0 123#11.22.33");
        assert_eq!(r.frame.data(), &[0x11, 0x22, 0x33]);
    }

    #[test]
    fn non_frames_are_skipped_and_malformed_frames_explained() {
        for l in ["", "# comment", "DROPCOUNT: 3", "  (1.0) x 123#00"] {
            assert!(matches!(parse_line(l), Ok(LogLine::NotAFrame)), "{l}");
        }
        for (l, why) in [
            ("(1.0 vcan0 123#00", "')'"),
            ("(1.0) vcan0 12#00", "3 (standard)"),
            ("(1.0) vcan0 800#00", "above 0x7FF"),
            ("(1.0) vcan0 123#0", "pairs"),
            ("(1.0) vcan0 123#112233445566778899", "too many"),
            ("(1.0) vcan0 123##1000000000000000000", "CAN FD length"),
            ("(abc) vcan0 123#00", "timestamp"),
            ("(1.0) vcan0", "no frame"),
            ("(1.0) vcan0 123#00 X", "unexpected"),
            ("(1.0) vcan0 123#R9", "0 to 8"),
        ] {
            let e = parse_line(l).unwrap_err();
            assert!(e.to_string().contains(why), "{l}: {e}");
        }
    }

    #[test]
    fn errors_are_kinds_to_match_on() {
        assert_eq!(
            parse_line("(1.0) vcan0 1G1#00").unwrap_err(),
            LogError::IdNotHex
        );
        assert_eq!(
            parse_line("(1.0) vcan0 123#00 X").unwrap_err(),
            LogError::TrailingText
        );
    }

    #[test]
    fn real_log_lines_parse() {
        let text = include_str!("../../tests/data/comma2k19_rav4_head.log");
        let mut interfaces = std::collections::BTreeSet::new();
        let mut frames = 0;
        for line in text.lines() {
            if let LogLine::Frame(r) = parse_line(line).unwrap() {
                interfaces.insert(r.interface);
                frames += 1;
            }
        }
        assert_eq!(frames, 400);
        assert_eq!(interfaces.into_iter().collect::<Vec<_>>(), ["can0", "can1"]);
        let speed = frame(text.lines().nth(2).unwrap());
        assert_eq!((speed.frame.id, speed.frame.extended), (0xB4, false));
        assert_eq!(speed.frame.data(), &[0, 0, 0, 0, 0x1D, 0x0B, 0x7A, 0x5E]);
    }

    /// The one-pass parser against the reference on every combination of the pieces a line
    /// is made of, valid or not, and on the real log.
    #[test]
    fn the_fast_parser_reads_what_the_reference_reads() {
        let times = [
            "(0000046408.584930)",
            "(1.5)",
            "(1436509052.249713123)",
            "(99999999999.999999)",
            "(9007199254740993.0)",
            "(12345678901234567890.1)",
            "(1.1234567890)",
            "(1.)",
            "(.5)",
            "(12345678.12345678)",
            "(123456789.987654321)",
            "(0.000000001)",
            "(98765432109876543.21)",
            "(1:2.3)",
            "(1.2\u{b9})",
            "(1..2)",
            "(1.2",
            "(1.2)x",
            "(1.0x)",
            "()",
            "(١.٢)",
        ];
        let gaps = ["", " ", "  ", "\t", " \x0C"];
        let ifaces = ["can0", "vcan1", "é", ""];
        let frames = [
            "0B4#000000001D0B7A5E",
            "0b4#00",
            "7FF#",
            "800#00",
            "1FFFFFFF#01",
            "20000080#00",
            "3FFFFFFF#00",
            "12345678#0102030405060708",
            "123#010203040506070809",
            "123#0",
            "123#0G",
            "123#11.22",
            "123#.",
            "123#1122334455667788_C",
            "123#11_9",
            "123#_",
            "123##1",
            "123##",
            "123##0112233445566778899AABB",
            "123##1_2",
            "123#R",
            "123#r8",
            "123#R9",
            "123#R12",
            "20000080#R",
            "45123#81:00:12345678#11",
            "G5#:",
            "12#00",
            "1234#00",
            "123",
            "#",
            "123#+1",
            "0B4#000000001D0B7A5",
            "00000123#00",
        ];
        let tails = ["", " R", " T", " X", " R T", "\r", "\r\n", " \r"];
        let mut n = 0;
        for t in times {
            for g in gaps {
                for i in ifaces {
                    for f in frames {
                        for tail in tails {
                            let line = format!("{t}{g}{i} {f}{tail}");
                            assert_eq!(parse_line(&line), reference::parse_line(&line), "{line:?}");
                            n += 1;
                        }
                    }
                }
            }
        }
        assert!(n > 10_000);
        let text = include_str!("../../tests/data/comma2k19_rav4_head.log");
        for line in text.lines() {
            assert_eq!(parse_line(line), reference::parse_line(line), "{line:?}");
        }
    }

    /// The word-at-a-time hex reader against the table, for every byte in every place.
    #[test]
    fn the_word_hex_reader_is_the_table() {
        for b in 0..=255u8 {
            for at in 0..8 {
                let mut chars = *b"09afAF5c";
                chars[at] = b;
                let word = u64::from_le_bytes(chars);
                let bad = not_hex(word);
                for (k, &c) in chars.iter().enumerate() {
                    let flagged = (bad >> (8 * k)) & 0xFF;
                    let expected = if HEX[usize::from(c)] == NOT_HEX {
                        0x80
                    } else {
                        0
                    };
                    assert_eq!(flagged, expected, "{chars:?} at {k}");
                }
                if bad == 0 {
                    let pairs: Vec<u8> = chars
                        .chunks(2)
                        .map(|p| (HEX[usize::from(p[0])] << 4) | HEX[usize::from(p[1])])
                        .collect();
                    assert_eq!(hex_pairs(word).to_le_bytes()[..4], pairs[..], "{chars:?}");
                    assert_eq!(hex_pairs(word) >> 32, 0);
                }
            }
        }
    }

    /// [`super::common_line_agrees`] on `line` with `next` after its `\n`.
    fn common_line_agrees(line: &[u8], next: &[u8]) -> bool {
        super::common_line_agrees(line, &[line, b"\n", next].concat())
    }

    /// The line reader that finds the line's end itself, against `parse_line_into` on the
    /// line cut at its `\n`: on the pieces of the test above, each followed by several next
    /// lines (or by too little for its word reads), and on the real log's lines with bytes
    /// changed at random.
    #[test]
    fn the_common_line_is_read_as_parse_line_into_reads_it() {
        let times = [
            "(0000046408.584930)",
            "(9007199254.740993)",
            "(9999999999.999999)",
            "(0000046408.5849x0)",
            "(000004/408.584930)",
            "(0000046408,584930)",
            "(0000046408.584930]",
            "(000004640.8584930)",
            "(1.5)",
            "(1.2",
            "(12345678901234567890.1)",
        ];
        let gaps = ["", " ", "  ", "\t"];
        let ifaces = ["can0", "vcan1", "é", "", "can0123", "can01234", "a\x01b"];
        let frames = [
            "0B4#000000001D0B7A5E",
            "0b4#00",
            "7FF#",
            "800#00",
            "1FFFFFFF#01",
            "20000080#00",
            "12345678#0102030405060708",
            "123#010203040506070809",
            "123#0",
            "123#0G",
            "123#0g",
            "123#11.22",
            "123#1122334455667788_C",
            "123##1",
            "123#R",
            "12#00",
            "1234#00",
            "12345678",
            "123#4567#00",
            "123#+1",
            "0B4#000000001D0B7A5",
            "0B4#@0`0Gfgf:0/0\x7F0",
        ];
        let tails = ["", " R", " X", "\r"];
        let nexts: [&[u8]; 4] = [
            b"(1.0) can0 123#0011223344556677",
            b"",
            b"0123456789ABCDEF",
            b"\n",
        ];
        let (mut n, mut read) = (0, 0);
        for t in times {
            for g in gaps {
                for i in ifaces {
                    for f in frames {
                        for tail in tails {
                            let line = format!("{t}{g}{i} {f}{tail}");
                            for next in nexts {
                                read += usize::from(common_line_agrees(line.as_bytes(), next));
                                n += 1;
                            }
                        }
                    }
                }
            }
        }
        assert!(n > 10_000 && read > 100, "{read} of {n}");
        let text = include_str!("../../tests/data/comma2k19_rav4_head.log");
        let lines: Vec<&[u8]> = text.lines().map(str::as_bytes).collect();
        for pair in lines.windows(2) {
            if pair[0].starts_with(b"(") {
                assert!(common_line_agrees(pair[0], pair[1]), "{:?}", pair[0]);
            }
        }
        let mut state = 0x2545_F491_4F6C_DD1Du64;
        let mut random = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let bytes = b"0123456789abcdefABCDEFgG#.() \t\r\n_R\x80\xFF:@`/";
        let (mut mangled, mut read) = (0, 0);
        for _ in 0..20 {
            for pair in lines.windows(2) {
                let mut line = pair[0].to_vec();
                for _ in 0..=random() % 2 {
                    let at = (random() % line.len() as u64) as usize;
                    let b = bytes[(random() % bytes.len() as u64) as usize];
                    match random() % 3 {
                        0 => line[at] = b,
                        1 => line.insert(at, b),
                        _ => drop(line.remove(at)),
                    }
                }
                // A line with a `\n` in it is two lines: the first is the one to compare.
                let cut = line.iter().position(|&b| b == b'\n').unwrap_or(line.len());
                read += usize::from(common_line_agrees(&line[..cut], pair[1]));
                mangled += 1;
            }
        }
        assert!(read > mangled / 10 && read < mangled, "{read} of {mangled}");
    }

    #[test]
    fn a_line_that_is_not_utf8_names_its_interface() {
        assert_eq!(
            parse_line_bytes(b"(1.0) can\xFF0 123#00"),
            Err(LogError::InterfaceNotUtf8)
        );
        assert!(matches!(
            parse_line_bytes(b"# \xFF"),
            Ok(LogLine::NotAFrame)
        ));
    }

    #[test]
    fn written_lines_read_back() {
        let mut out = Vec::new();
        write_frame(
            &mut out,
            1_700_000_000_010_000,
            "vcan0",
            0x3A0,
            false,
            &[1, 0xAB],
        )
        .unwrap();
        write_frame(&mut out, 999_999, "can1", 0x1234_5678, true, &[]).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert_eq!(
            text,
            "(1700000000.010000) vcan0 3A0#01AB\n(0000000000.999999) can1 12345678#\n"
        );
        let r = frame(text.lines().next().unwrap());
        assert_eq!((r.frame.id, r.frame.data()), (0x3A0, &[1u8, 0xAB][..]));
    }

    #[test]
    fn microseconds_round_into_the_next_second() {
        assert_eq!(micros(1_700_000_000.01), 1_700_000_000_010_000);
        assert_eq!(micros(0.999_999_7), 1_000_000);
        assert_eq!(micros(-1.0), 0);
    }
}
