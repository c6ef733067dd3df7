//! DBC files: parsed by can-dbc, checked for meaning here, and decoded and encoded by our own
//! code, bit for bit as cantools does it.
//!
//! Bit numbering follows the DBC convention cantools implements: a start bit is
//! `byte × 8 + bit`, with bit 0 the least significant bit of its byte. An Intel (`@1`) signal's
//! start bit is its least significant bit and it runs upwards through the payload read as a
//! little-endian integer. A Motorola (`@0`) signal's start bit is its most significant bit; in
//! the "big-endian linear" numbering `8·(s/8) + 7 − s%8` its bits are consecutive, MSB first.
//!
//! Decoding allocates nothing: a signal reads straight from the payload slice.
//!
//! Two CANdb++ features that can-dbc parses but leaves to its user are resolved here as
//! cantools does: names longer than 32 characters, which CANdb++ keeps in the
//! `SystemMessageLongSymbol` and `SystemSignalLongSymbol` attributes (the long name becomes the
//! name; the short one is kept, and lookups take either), and extended multiplexing
//! (`SG_MUL_VAL_`), where a signal names its multiplexor and the ranges of its values, and a
//! multiplexor may itself be multiplexed: a signal is present when every multiplexor up its
//! chain has a value that selects it.

use std::collections::HashMap;
use std::fmt;
use std::path::{Path, PathBuf};

use can_dbc::{ByteOrder, MessageId, MultiplexIndicator, SignalExtendedValueType, ValueType};

/// How a signal's raw bits are to be read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RawKind {
    Unsigned,
    Signed,
    Float32,
    Float64,
}

/// One signal, ready to decode and encode.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalDef {
    pub name: String,
    pub start_bit: u32,
    pub size: u32,
    pub little_endian: bool,
    pub kind: RawKind,
    pub factor: f64,
    pub offset: f64,
    pub min: f64,
    pub max: f64,
    pub unit: String,
    pub comment: Option<String>,
    /// Present only when the message's multiplexor has this value (the `mN` of its `SG_` line).
    pub multiplexed_by: Option<u64>,
    pub is_multiplexor: bool,
    /// The multiplexor that selects this signal and the values that do, when multiplexed.
    pub mux: Option<Mux>,
    /// The DBC's own name, when `name` is the long one (`SystemSignalLongSymbol`).
    pub short_name: Option<String>,
}

/// What selects a multiplexed signal: the multiplexor signal's index in its message and its
/// raw values that do (inclusive ranges; one value without `SG_MUL_VAL_`).
#[derive(Debug, Clone, PartialEq)]
pub struct Mux {
    pub switch: usize,
    pub ranges: Vec<(u64, u64)>,
}

/// One message.
#[derive(Debug, Clone, PartialEq)]
pub struct MessageDef {
    pub name: String,
    /// The CAN ID without flags.
    pub id: u32,
    pub extended: bool,
    /// Payload length in bytes (up to 64 for CAN FD).
    pub size: usize,
    pub signals: Vec<SignalDef>,
    pub comment: Option<String>,
    /// Index of the (first) plain multiplexor signal (`M`), if the message has one.
    pub multiplexor: Option<usize>,
    /// The DBC's own name, when `name` is the long one (`SystemMessageLongSymbol`).
    pub short_name: Option<String>,
}

/// A loaded, validated DBC.
#[derive(Debug, Clone, Default)]
pub struct Database {
    messages: Vec<MessageDef>,
    by_id: IdIndex,
}

/// Message indices by ID: a table for the standard IDs, so that a frame's message is found by
/// indexing (a SipHash of the ID cost more than the rest of an unmapped frame's handling),
/// and a map for the extended ones.
#[derive(Debug, Clone, Default)]
struct IdIndex {
    /// Indexed by standard ID; [`IdIndex::NONE`] where no message has it.
    standard: Vec<u32>,
    extended: HashMap<u32, usize>,
}

impl IdIndex {
    const NONE: u32 = u32::MAX;

    #[inline]
    fn get(&self, id: u32, extended: bool) -> Option<usize> {
        if extended {
            return self.extended.get(&id).copied();
        }
        match self.standard.get(id as usize) {
            Some(&i) if i != Self::NONE => Some(i as usize),
            _ => None,
        }
    }

    fn insert(&mut self, id: u32, extended: bool, index: usize) {
        if extended {
            self.extended.insert(id, index);
        } else {
            // A standard ID is at most 0x7FF (the parse checks), so the table is 8 KiB.
            let slot = id as usize;
            if self.standard.len() <= slot {
                self.standard.resize((slot + 1).max(0x800), Self::NONE);
            }
            self.standard[slot] = u32::try_from(index).expect("fewer than 2^32 messages");
        }
    }
}

/// A DBC file that cannot be used: the file, and why.
#[derive(Debug, thiserror::Error)]
pub enum DbcError {
    /// The I/O error is the source, so that `{:#}` prints `FILE: why` once.
    #[error("{}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: neither UTF-8 nor cp1252", path.display())]
    Encoding { path: PathBuf },
    #[error("{}: {error}", path.display())]
    Invalid { path: PathBuf, error: DbcParseError },
}

/// Why DBC text cannot be used, with the line (and message and signal) it is about.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DbcParseError {
    #[error("line {line}, column {column}: syntax error near `{snippet}`")]
    Syntax {
        line: usize,
        column: usize,
        snippet: String,
    },
    /// A can-dbc error without a position.
    #[error("{0}")]
    Unparsed(String),
    #[error("the file is empty")]
    Empty,
    #[error("no message is defined (no BO_ line): is this the right DBC?")]
    NoMessages,
    #[error("line {line}: message ID {raw} is out of range")]
    IdOutOfRange { line: usize, raw: u64 },
    #[error(
        "line {line}: message ID {raw} (0x{id:X}) is above 0x7FF but lacks the extended bit \
         (add 0x80000000 for a 29-bit ID)"
    )]
    IdWithoutExtendedBit { line: usize, raw: u64, id: u64 },
    #[error("{at}: length {size} is more than 64 bytes")]
    MessageTooLong { at: MessageAt, size: u64 },
    #[error("{at}: the same ID as message {first}")]
    DuplicateId { at: MessageAt, first: String },
    #[error("{at}, signal {signal}: {problem}")]
    Signal {
        at: MessageAt,
        signal: String,
        problem: SignalProblem,
    },
}

/// Where a message is defined: `line 9: message M (0x064)`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MessageAt {
    pub line: usize,
    pub name: String,
    pub id: u32,
    pub extended: bool,
}

impl fmt::Display for MessageAt {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "line {}: message {} ({})",
            self.line,
            self.name,
            IdText(self.id, self.extended)
        )
    }
}

/// What can-dbc accepts but has no meaning.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SignalProblem {
    #[error("size {0} bits (must be 1 to 64)")]
    Size(u64),
    #[error("factor {0} (must be finite and non-zero)")]
    Factor(f64),
    #[error("offset {0} is not finite")]
    Offset(f64),
    #[error("a {bits}-bit float of {size} bits")]
    FloatSize { bits: u32, size: u64 },
    #[error("its multiplexor is not a signal of the message")]
    NoMultiplexor,
    #[error("bits start {start}, size {size} reach past the end of the {len}-byte frame")]
    PastTheEnd { start: u64, size: u64, len: usize },
}

/// An encoding that cannot be done.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EncodeError {
    #[error("signal {signal}: {value} is not a finite number")]
    NotFinite { signal: String, value: f64 },
    #[error("signal {signal}: {value} is outside what {size} bits can carry")]
    OutOfRange {
        signal: String,
        value: f64,
        size: u32,
    },
    #[error("signal {signal} does not fit in a payload of {len} bytes")]
    PayloadTooShort { signal: String, len: usize },
}

impl Database {
    pub fn load(path: &Path) -> Result<Self, DbcError> {
        let bytes = std::fs::read(path).map_err(|source| DbcError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        // DBCs from Vector tools are often cp1252; UTF-8 is tried first.
        let text = match String::from_utf8(bytes) {
            Ok(t) => t,
            Err(e) => can_dbc::decode_cp1252(e.as_bytes())
                .map(|c| c.into_owned())
                .ok_or_else(|| DbcError::Encoding {
                    path: path.to_path_buf(),
                })?,
        };
        Self::parse(&text).map_err(|error| DbcError::Invalid {
            path: path.to_path_buf(),
            error,
        })
    }

    /// Parses and validates DBC text. Errors name the line, message and signal. A DBC that
    /// defines no message is an error: frictiond could decode nothing with it.
    pub fn parse(text: &str) -> Result<Self, DbcParseError> {
        if text.trim().is_empty() {
            return Err(DbcParseError::Empty);
        }
        let ids = scan_message_ids(text)?;
        let dbc = can_dbc::Dbc::try_from(text).map_err(|e| describe_parse_error(text, &e))?;
        let mut db = Database::default();
        // How many messages of each raw ID came before: the n-th of an ID is on the n-th
        // `BO_` line of it (a duplicate is named by its own line, not the first's).
        let mut seen: HashMap<u32, usize> = HashMap::new();
        for m in &dbc.messages {
            let (id, extended) = match m.id {
                MessageId::Standard(id) => (u32::from(id), false),
                MessageId::Extended(id) => (id, true),
            };
            let nth = seen.entry(m.id.raw()).or_default();
            let line = (ids.iter().filter(|x| x.raw == m.id.raw()))
                .nth(*nth)
                .map_or(0, |x| x.line);
            *nth += 1;
            let at = || MessageAt {
                line,
                name: m.name.clone(),
                id,
                extended,
            };
            if m.size > 64 {
                return Err(DbcParseError::MessageTooLong {
                    at: at(),
                    size: m.size,
                });
            }
            if let Some(first) = db.by_id.get(id, extended) {
                return Err(DbcParseError::DuplicateId {
                    at: at(),
                    first: db.messages[first].name.clone(),
                });
            }
            let mut signals = Vec::with_capacity(m.signals.len());
            let mut multiplexor = None;
            for s in &m.signals {
                let kind = match dbc.extended_value_type_for_signal(m.id, &s.name) {
                    Some(SignalExtendedValueType::IEEEfloat32Bit) => RawKind::Float32,
                    Some(SignalExtendedValueType::IEEEdouble64bit) => RawKind::Float64,
                    _ if s.value_type == ValueType::Signed => RawKind::Signed,
                    _ => RawKind::Unsigned,
                };
                let def = SignalDef {
                    name: s.name.clone(),
                    start_bit: s.start_bit as u32,
                    size: s.size as u32,
                    little_endian: s.byte_order == ByteOrder::LittleEndian,
                    kind,
                    factor: s.factor,
                    offset: s.offset,
                    min: numeric(&s.min),
                    max: numeric(&s.max),
                    unit: s.unit.clone(),
                    comment: dbc.signal_comment(m.id, &s.name).map(str::to_string),
                    multiplexed_by: match s.multiplexer_indicator {
                        MultiplexIndicator::MultiplexedSignal(v)
                        | MultiplexIndicator::MultiplexorAndMultiplexedSignal(v) => Some(v),
                        _ => None,
                    },
                    is_multiplexor: matches!(
                        s.multiplexer_indicator,
                        MultiplexIndicator::Multiplexor
                    ),
                    mux: None,
                    short_name: None,
                };
                validate_signal(&def, s.start_bit, s.size, m.size as usize).map_err(|problem| {
                    DbcParseError::Signal {
                        at: at(),
                        signal: s.name.clone(),
                        problem,
                    }
                })?;
                if def.is_multiplexor && multiplexor.is_none() {
                    multiplexor = Some(signals.len());
                }
                signals.push(def);
            }
            resolve_multiplexing(&dbc, m.id, &mut signals, multiplexor).map_err(
                |(signal, problem)| DbcParseError::Signal {
                    at: at(),
                    signal,
                    problem,
                },
            )?;
            for s in &mut signals {
                if let Some(long) = long_signal_name(&dbc, m.id, &s.name) {
                    s.short_name = Some(std::mem::replace(&mut s.name, long.to_string()));
                }
            }
            let (name, short_name) = match long_message_name(&dbc, m.id) {
                Some(long) => (long.to_string(), Some(m.name.clone())),
                None => (m.name.clone(), None),
            };
            db.by_id.insert(id, extended, db.messages.len());
            db.messages.push(MessageDef {
                name,
                id,
                extended,
                size: m.size as usize,
                signals,
                comment: dbc.message_comment(m.id).map(str::to_string),
                multiplexor,
                short_name,
            });
        }
        if db.messages.is_empty() {
            return Err(DbcParseError::NoMessages);
        }
        Ok(db)
    }

    /// Every message, in the order of the file.
    pub fn messages(&self) -> &[MessageDef] {
        &self.messages
    }

    /// The message at `index` (from [`Database::message_index`] or [`Database::message_by_name`]).
    pub fn message(&self, index: usize) -> &MessageDef {
        &self.messages[index]
    }

    pub fn message_by_id(&self, id: u32, extended: bool) -> Option<&MessageDef> {
        self.by_id.get(id, extended).map(|i| &self.messages[i])
    }

    pub fn message_index(&self, id: u32, extended: bool) -> Option<usize> {
        self.by_id.get(id, extended)
    }

    /// The message of this name, long or short.
    pub fn message_by_name(&self, name: &str) -> Option<(usize, &MessageDef)> {
        self.messages
            .iter()
            .enumerate()
            .find(|(_, m)| m.is_named(name))
    }
}

/// Sets each multiplexed signal's [`Mux`]: from its `SG_MUL_VAL_` line if it has one, else
/// the message's plain multiplexor with the value of its `mN`. The names are the short ones.
fn resolve_multiplexing(
    dbc: &can_dbc::Dbc,
    id: MessageId,
    signals: &mut [SignalDef],
    multiplexor: Option<usize>,
) -> Result<(), (String, SignalProblem)> {
    for k in 0..signals.len() {
        let Some(value) = signals[k].multiplexed_by else {
            continue;
        };
        let extended = dbc
            .extended_multiplex
            .iter()
            .find(|x| x.message_id == id && x.signal_name == signals[k].name);
        let mux = match extended {
            Some(x) => {
                let switch = signals
                    .iter()
                    .position(|s| s.name == x.multiplexor_signal_name)
                    .filter(|&i| i != k)
                    .ok_or((signals[k].name.clone(), SignalProblem::NoMultiplexor))?;
                let ranges = x
                    .mappings
                    .iter()
                    .map(|r| (r.min_value, r.max_value))
                    .collect();
                Mux { switch, ranges }
            }
            None => {
                let switch = multiplexor
                    .filter(|&i| i != k)
                    .ok_or((signals[k].name.clone(), SignalProblem::NoMultiplexor))?;
                Mux {
                    switch,
                    ranges: vec![(value, value)],
                }
            }
        };
        signals[k].mux = Some(mux);
    }
    Ok(())
}

fn long_message_name(dbc: &can_dbc::Dbc, id: MessageId) -> Option<&str> {
    dbc.attribute_values_message
        .iter()
        .find(|a| a.name == "SystemMessageLongSymbol" && a.message_id == id)
        .and_then(|a| match &a.value {
            can_dbc::AttributeValue::String(s) if !s.is_empty() => Some(s.as_str()),
            _ => None,
        })
}

fn long_signal_name<'a>(dbc: &'a can_dbc::Dbc, id: MessageId, signal: &str) -> Option<&'a str> {
    dbc.attribute_values_signal
        .iter()
        .find(|a| {
            a.name == "SystemSignalLongSymbol" && a.message_id == id && a.signal_name == signal
        })
        .and_then(|a| match &a.value {
            can_dbc::AttributeValue::String(s) if !s.is_empty() => Some(s.as_str()),
            _ => None,
        })
}

fn numeric(v: &can_dbc::NumericValue) -> f64 {
    match *v {
        can_dbc::NumericValue::Uint(u) => u as f64,
        can_dbc::NumericValue::Int(i) => i as f64,
        can_dbc::NumericValue::Double(d) => d,
    }
}

/// A CAN ID as frictiond prints it: 3 hex digits for a standard ID, 8 for an extended one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IdText(pub u32, pub bool);

impl fmt::Display for IdText {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            IdText(id, true) => write!(f, "0x{id:08X}"),
            IdText(id, false) => write!(f, "0x{id:03X}"),
        }
    }
}

/// What can-dbc accepts without meaning.
fn validate_signal(s: &SignalDef, start: u64, size: u64, len: usize) -> Result<(), SignalProblem> {
    if size == 0 || size > 64 {
        return Err(SignalProblem::Size(size));
    }
    if !s.factor.is_finite() || s.factor == 0.0 {
        return Err(SignalProblem::Factor(s.factor));
    }
    if !s.offset.is_finite() {
        return Err(SignalProblem::Offset(s.offset));
    }
    match s.kind {
        RawKind::Float32 if size != 32 => return Err(SignalProblem::FloatSize { bits: 32, size }),
        RawKind::Float64 if size != 64 => return Err(SignalProblem::FloatSize { bits: 64, size }),
        _ => {}
    }
    let bits = 8 * len as u64;
    // The start bit is any u64 can-dbc read: inside the payload before any sum.
    let fits = start < bits
        && if s.little_endian {
            start + size <= bits
        } else {
            let msb = 8 * (start / 8) + 7 - start % 8;
            msb + size <= bits
        };
    if !fits {
        return Err(SignalProblem::PastTheEnd { start, size, len });
    }
    Ok(())
}

struct ScannedId {
    raw: u32,
    line: usize,
}

/// Reads each `BO_ <id>` before can-dbc does, because can-dbc silently truncates an ID above
/// 0x7FF that lacks the extended bit (0x12345 became 0x2345), and to know each message's line.
fn scan_message_ids(text: &str) -> Result<Vec<ScannedId>, DbcParseError> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        // `BO_` and any blank after it (can-dbc takes a tab there as well as a space).
        let Some(rest) =
            (line.trim_start().strip_prefix("BO_")).filter(|rest| rest.starts_with([' ', '\t']))
        else {
            continue;
        };
        let Some(token) = rest.split_whitespace().next() else {
            continue;
        };
        let Ok(raw) = token.parse::<u64>() else {
            continue; // can-dbc reports the syntax error with its position
        };
        let extended = raw & 0x8000_0000 != 0;
        let id = raw & 0x7FFF_FFFF;
        let line = i + 1;
        if raw > u64::from(u32::MAX) || (extended && id > 0x1FFF_FFFF) {
            return Err(DbcParseError::IdOutOfRange { line, raw });
        }
        if !extended && id > 0x7FF {
            return Err(DbcParseError::IdWithoutExtendedBit { line, raw, id });
        }
        out.push(ScannedId {
            raw: raw as u32,
            line,
        });
    }
    Ok(out)
}

fn describe_parse_error(text: &str, e: &can_dbc::DbcError) -> DbcParseError {
    // pest's message carries the position as ` --> LINE:COL`.
    let message = e.to_string();
    let position = message.split_once("--> ").and_then(|(_, rest)| {
        let (line, rest) = rest.split_once(':')?;
        let column: String = rest.chars().take_while(char::is_ascii_digit).collect();
        Some((line.trim().parse::<usize>().ok()?, column.parse().ok()?))
    });
    match position {
        Some((line, column)) => DbcParseError::Syntax {
            line,
            column,
            snippet: text
                .lines()
                .nth(line.saturating_sub(1))
                .unwrap_or("")
                .trim()
                .to_string(),
        },
        None => DbcParseError::Unparsed(message),
    }
}

/// A bit of the payload, in the convention of the signal's byte order.
#[inline]
fn bit(data: &[u8], index: u32) -> u64 {
    u64::from((data[(index / 8) as usize] >> (index % 8)) & 1)
}

impl SignalDef {
    /// The raw integer, or None if the payload is too short for the signal.
    #[inline]
    pub fn raw(&self, data: &[u8]) -> Option<u64> {
        if !self.fits(data.len()) {
            return None;
        }
        if data.len() > 8 {
            return Some(self.raw_bits(data));
        }
        // A classic payload is one u64: the signal is a shift and a mask of it (a bit at a
        // time cost as much as the rest of a decoded frame's handling).
        Some(self.word_bits(load_word(data)))
    }

    /// Whether the signal lies within `len` bytes.
    #[inline]
    fn fits(&self, len: usize) -> bool {
        let end = if self.little_endian {
            self.start_bit + self.size
        } else {
            self.msb() + self.size
        };
        end.div_ceil(8) as usize <= len
    }

    /// The big-endian linear index of the signal's most significant bit (Motorola order).
    #[inline]
    fn msb(&self) -> u32 {
        8 * (self.start_bit / 8) + 7 - self.start_bit % 8
    }

    /// The signal's bits of a payload of up to 8 bytes read as [`load_word`] reads it: byte 0
    /// lowest for Intel order, highest (swapped) for Motorola order. The signal fits.
    #[inline]
    fn word_bits(&self, word: u64) -> u64 {
        let shifted = if self.little_endian {
            word.wrapping_shr(self.start_bit)
        } else {
            // The signal's last bit is linear index msb + size - 1, bit 64 - (msb + size).
            word.swap_bytes()
                .wrapping_shr(64 - (self.msb() + self.size))
        };
        shifted & self.mask()
    }

    /// `size` ones (all of them for 64 bits or more; none for 0).
    #[inline]
    fn mask(&self) -> u64 {
        match self.size {
            0 => 0,
            s if s >= 64 => u64::MAX,
            s => (1 << s) - 1,
        }
    }

    /// [`SignalDef::raw`] a bit at a time, for CAN FD payloads (and the tests' reference).
    fn raw_bits(&self, data: &[u8]) -> u64 {
        let mut value = 0u64;
        if self.little_endian {
            for i in 0..self.size {
                value |= bit(data, self.start_bit + i) << i;
            }
        } else {
            let msb = self.msb();
            for i in 0..self.size {
                let j = msb + i; // big-endian linear index
                let index = 8 * (j / 8) + 7 - j % 8;
                value = (value << 1) | bit(data, index);
            }
        }
        value
    }

    /// The physical value, or None if the payload is too short.
    pub fn decode(&self, data: &[u8]) -> Option<f64> {
        let raw = self.raw(data)?;
        let number = match self.kind {
            RawKind::Unsigned => raw as f64,
            RawKind::Signed => {
                let shift = 64 - self.size;
                (((raw << shift) as i64) >> shift) as f64
            }
            RawKind::Float32 => f64::from(f32::from_bits(raw as u32)),
            RawKind::Float64 => f64::from_bits(raw),
        };
        Some(number * self.factor + self.offset)
    }

    /// The raw integer for a physical value: `(value − offset)/factor`, rounded half to even
    /// as cantools does, and checked to fit.
    pub fn raw_for(&self, value: f64) -> Result<u64, EncodeError> {
        if !value.is_finite() {
            return Err(EncodeError::NotFinite {
                signal: self.name.clone(),
                value,
            });
        }
        let scaled = (value - self.offset) / self.factor;
        let out_of_range = || EncodeError::OutOfRange {
            signal: self.name.clone(),
            value,
            size: self.size,
        };
        Ok(match self.kind {
            RawKind::Float32 => u64::from((scaled as f32).to_bits()),
            RawKind::Float64 => scaled.to_bits(),
            RawKind::Unsigned => {
                let r = scaled.round_ties_even();
                let max = if self.size == 64 {
                    u64::MAX as f64
                } else {
                    ((1u64 << self.size) - 1) as f64
                };
                if !(0.0..=max).contains(&r) {
                    return Err(out_of_range());
                }
                r as u64
            }
            RawKind::Signed => {
                let r = scaled.round_ties_even();
                let half = 2f64.powi(self.size as i32 - 1);
                if r < -half || r > half - 1.0 {
                    return Err(out_of_range());
                }
                let mask = if self.size == 64 {
                    u64::MAX
                } else {
                    (1u64 << self.size) - 1
                };
                (r as i64 as u64) & mask
            }
        })
    }

    /// Writes a physical value into the payload, leaving other bits alone.
    pub fn encode(&self, value: f64, data: &mut [u8]) -> Result<(), EncodeError> {
        let raw = self.raw_for(value)?;
        self.write_raw(raw, data)
    }

    pub fn write_raw(&self, raw: u64, data: &mut [u8]) -> Result<(), EncodeError> {
        if !self.fits(data.len()) {
            return Err(EncodeError::PayloadTooShort {
                signal: self.name.clone(),
                len: data.len(),
            });
        }
        if data.len() <= 8 {
            // As `raw`: the payload as one u64, the signal's bits replaced in it.
            let mask = self.mask();
            let (bits, field) = if self.little_endian {
                let shift = self.start_bit;
                ((raw & mask).wrapping_shl(shift), mask.wrapping_shl(shift))
            } else {
                let shift = 64 - (self.msb() + self.size);
                (
                    (raw & mask).wrapping_shl(shift).swap_bytes(),
                    mask.wrapping_shl(shift).swap_bytes(),
                )
            };
            let word = (load_word(data) & !field) | bits;
            store_word(word, data);
            return Ok(());
        }
        self.write_bits(raw, data);
        Ok(())
    }

    /// [`SignalDef::write_raw`] a bit at a time, for CAN FD payloads (and the tests' reference).
    fn write_bits(&self, raw: u64, data: &mut [u8]) {
        let mut set = |index: u32, on: bool| {
            let (byte, b) = ((index / 8) as usize, index % 8);
            if on {
                data[byte] |= 1 << b;
            } else {
                data[byte] &= !(1 << b);
            }
        };
        if self.little_endian {
            for i in 0..self.size {
                set(self.start_bit + i, (raw >> i) & 1 == 1);
            }
        } else {
            let msb = self.msb();
            for i in 0..self.size {
                let j = msb + i;
                set(
                    8 * (j / 8) + 7 - j % 8,
                    (raw >> (self.size - 1 - i)) & 1 == 1,
                );
            }
        }
    }
}

/// Up to 8 payload bytes as a u64, byte 0 lowest, missing bytes 0.
#[inline]
fn load_word(data: &[u8]) -> u64 {
    if let Ok(bytes) = <[u8; 8]>::try_from(data) {
        return u64::from_le_bytes(bytes);
    }
    (data.iter().rev()).fold(0, |word, &b| (word << 8) | u64::from(b))
}

/// The inverse of [`load_word`] for `data.len()` (at most 8) bytes.
#[inline]
fn store_word(word: u64, data: &mut [u8]) {
    let bytes = word.to_le_bytes();
    if let Ok(whole) = <&mut [u8; 8]>::try_from(&mut *data) {
        *whole = bytes;
        return;
    }
    data.copy_from_slice(&bytes[..data.len()]);
}

impl MessageDef {
    /// Whether `name` is this message's name or, when that is the long one, the DBC's own.
    pub fn is_named(&self, name: &str) -> bool {
        self.name == name || self.short_name.as_deref() == Some(name)
    }

    /// True when signal `index` is present in this payload: always, unless multiplexed; then
    /// when its multiplexor selects it, and that multiplexor is present itself.
    pub fn signal_present(&self, index: usize, data: &[u8]) -> bool {
        let mut i = index;
        // A chain longer than the message has signals is a cycle: such a signal is never sent.
        for _ in 0..=self.signals.len() {
            let Some(mux) = &self.signals[i].mux else {
                return true;
            };
            let Some(value) = self.signals[mux.switch].raw(data) else {
                return false;
            };
            if !mux
                .ranges
                .iter()
                .any(|&(lo, hi)| (lo..=hi).contains(&value))
            {
                return false;
            }
            i = mux.switch;
        }
        false
    }

    /// The signal of this name, long or short.
    pub fn signal_index(&self, name: &str) -> Option<usize> {
        self.signals
            .iter()
            .position(|s| s.name == name || s.short_name.as_deref() == Some(name))
    }
}

impl fmt::Display for MessageDef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ({})", self.name, IdText(self.id, self.extended))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEAD: &str = "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: ECU\n\n";

    fn db(body: &str) -> Result<Database, String> {
        Database::parse(&format!("{HEAD}{body}")).map_err(|e| e.to_string())
    }

    #[test]
    fn rejects_zero_size_and_overlong_signals() {
        let e = db("BO_ 100 M: 8 ECU\n SG_ S : 0|0@1+ (1,0) [0|0] \"\" ECU\n").unwrap_err();
        assert!(
            e.contains("message M (0x064)") && e.contains("signal S") && e.contains("size 0"),
            "{e}"
        );
        let e = db("BO_ 100 M: 8 ECU\n SG_ S : 60|8@1+ (1,0) [0|0] \"\" ECU\n").unwrap_err();
        assert!(e.contains("past the end"), "{e}");
        let e = db("BO_ 100 M: 2 ECU\n SG_ S : 7|16@0+ (1,0) [0|0] \"\" ECU\n");
        assert!(e.is_ok(), "a Motorola signal filling both bytes fits");
        let e = db("BO_ 100 M: 2 ECU\n SG_ S : 0|16@0+ (1,0) [0|0] \"\" ECU\n").unwrap_err();
        assert!(e.contains("past the end"), "{e}");
    }

    #[test]
    fn rejects_truncated_and_duplicate_ids_and_bad_factors() {
        let e = db("BO_ 74565 M: 8 ECU\n").unwrap_err();
        assert!(
            e.contains("line 9") && e.contains("0x12345") && e.contains("extended"),
            "{e}"
        );
        let e = db("BO_ 100 A: 8 ECU\n\nBO_ 100 B: 8 ECU\n").unwrap_err();
        assert!(
            e.contains("message B") && e.contains("same ID as message A"),
            "{e}"
        );
        let e = db("BO_ 100 M: 8 ECU\n SG_ S : 0|8@1+ (1e400,0) [0|0] \"\" ECU\n").unwrap_err();
        assert!(e.contains("factor"), "{e}");
    }

    #[test]
    fn errors_are_kinds_to_match_on() {
        let parse = |body: &str| Database::parse(&format!("{HEAD}{body}")).unwrap_err();
        assert_eq!(
            parse("BO_ 74565 M: 8 ECU\n"),
            DbcParseError::IdWithoutExtendedBit {
                line: 9,
                raw: 74565,
                id: 0x12345
            }
        );
        match parse("BO_ 100 M: 8 ECU\n SG_ S : 60|8@1+ (1,0) [0|0] \"\" ECU\n") {
            DbcParseError::Signal {
                at,
                signal,
                problem,
            } => {
                assert_eq!((at.line, at.name.as_str(), at.id), (9, "M", 100));
                assert_eq!(signal, "S");
                assert_eq!(
                    problem,
                    SignalProblem::PastTheEnd {
                        start: 60,
                        size: 8,
                        len: 8
                    }
                );
            }
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            parse("BO_ 100 M: 8 ECU\n SG_ S : 0|8@1+ (1,0 [0|0] \"\" ECU\n"),
            DbcParseError::Syntax { line: 10, .. }
        ));
    }

    #[test]
    fn a_dbc_without_messages_is_an_error() {
        assert_eq!(Database::parse("").unwrap_err(), DbcParseError::Empty);
        assert_eq!(Database::parse(" \n\n").unwrap_err(), DbcParseError::Empty);
        assert_eq!(
            Database::parse(HEAD).unwrap_err(),
            DbcParseError::NoMessages
        );
    }

    #[test]
    fn syntax_errors_name_the_line() {
        let e = db("BO_ 100 M: 8 ECU\n SG_ S : 0|8@1+ (1,0 [0|0] \"\" ECU\n").unwrap_err();
        assert!(e.contains("line 10"), "{e}");
    }

    #[test]
    fn motorola_signal_crossing_bytes() {
        // Toyota's STEER_ANGLE: 3|12@0- (1.5,0): MSB is bit 3 of byte 0, then all of byte 1.
        let d =
            db("BO_ 37 STEER: 8 ECU\n SG_ A : 3|12@0- (1.5,0) [-1500|1500] \"deg\" ECU\n").unwrap();
        let s = &d.messages()[0].signals[0];
        let mut data = [0u8; 8];
        s.encode(-45.0, &mut data).unwrap();
        // -30 raw in 12 bits = 0xFE2: byte0 low nibble 0xF, byte1 0xE2.
        assert_eq!(&data[..2], &[0x0F, 0xE2]);
        assert_eq!(s.decode(&data), Some(-45.0));
    }

    /// The word-at-a-time reads and writes against the bit-at-a-time ones they replaced, for
    /// every start, size and byte order on payloads of 0 to 8 bytes (and past the end).
    #[test]
    fn word_reads_and_writes_are_the_bit_loops() {
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut random = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut checked = 0;
        for little_endian in [true, false] {
            for start_bit in 0..72 {
                for size in 0..=64 {
                    let s = SignalDef {
                        name: "S".into(),
                        start_bit,
                        size,
                        little_endian,
                        kind: RawKind::Unsigned,
                        factor: 1.0,
                        offset: 0.0,
                        min: 0.0,
                        max: 0.0,
                        unit: String::new(),
                        comment: None,
                        multiplexed_by: None,
                        is_multiplexor: false,
                        mux: None,
                        short_name: None,
                    };
                    for len in 0..=8 {
                        let data = random().to_le_bytes();
                        let data = &data[..len];
                        let expected = s.fits(len).then(|| s.raw_bits(data));
                        assert_eq!(s.raw(data), expected, "{s:?} on {data:02X?}");
                        let raw = random();
                        let mut written = data.to_vec();
                        let result = s.write_raw(raw, &mut written);
                        assert_eq!(result.is_ok(), s.fits(len));
                        if result.is_ok() {
                            let mut reference = data.to_vec();
                            s.write_bits(raw, &mut reference);
                            assert_eq!(written, reference, "{s:?} {raw:X} on {data:02X?}");
                            checked += 1;
                        } else {
                            assert_eq!(written, data, "a failed write leaves the payload");
                        }
                    }
                }
            }
        }
        assert!(checked > 10_000, "{checked}");
    }

    #[test]
    fn messages_are_found_by_id() {
        let d = db("BO_ 2047 A: 8 ECU\nBO_ 5 B: 8 ECU\nBO_ 2147483653 C: 8 ECU\n").unwrap();
        assert_eq!(d.message_index(0x7FF, false), Some(0));
        assert_eq!(d.message_index(5, false), Some(1));
        assert_eq!(d.message_index(5, true), Some(2));
        assert_eq!(d.message_by_id(5, true).map(|m| m.name.as_str()), Some("C"));
        for (id, extended) in [(6, false), (0x800, false), (u32::MAX, false), (6, true)] {
            assert_eq!(d.message_index(id, extended), None, "{id:X} {extended}");
        }
    }
}
