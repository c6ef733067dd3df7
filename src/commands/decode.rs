//! `frictiond decode`: each frame's signals, decoded with frictiond's own codec (the job of
//! `cantools decode`).

use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, StdoutLock, Write};
use std::path::PathBuf;

use anyhow::Context;
use frictiond::can::dbc::Database;
use frictiond::can::log::{FrameKind, LogLine, parse_line};
use frictiond::gateway::pipeline::{RejectReason, Rejected};

#[derive(clap::Args)]
pub struct Args {
    /// The DBC.
    #[arg(long)]
    dbc: PathBuf,
    /// The candump log.
    log: PathBuf,
    /// Only these messages (names, comma-separated).
    #[arg(long, value_delimiter = ',')]
    messages: Vec<String>,
    /// Write `time,interface,message,signal,value,unit` rows (RFC 4180 CSV) instead of text.
    #[arg(long)]
    csv: Option<PathBuf>,
}

/// Where decoded signals go: text lines on stdout, or CSV rows.
enum Output {
    Text(BufWriter<StdoutLock<'static>>),
    Csv(Box<csv::Writer<BufWriter<File>>>),
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    if let Some(csv) = &a.csv {
        super::refuse_overwriting(&a.log, csv, "--csv")?;
        super::refuse_overwriting(&a.dbc, csv, "--csv")?;
    }
    let db = Database::load(&a.dbc)?;
    for name in &a.messages {
        anyhow::ensure!(
            db.message_by_name(name).is_some(),
            "{}: no message {name}",
            a.dbc.display()
        );
    }
    let log = File::open(&a.log).with_context(|| format!("cannot open {}", a.log.display()))?;
    let mut out = match &a.csv {
        Some(p) => {
            let mut w = csv::Writer::from_writer(super::create(p)?);
            w.write_record(["time", "interface", "message", "signal", "value", "unit"])?;
            Output::Csv(Box::new(w))
        }
        None => Output::Text(BufWriter::new(std::io::stdout().lock())),
    };
    let (mut decoded, mut rejected) = (0u64, 0u64);
    let mut reader = BufReader::new(log);
    let mut bytes = Vec::new();
    for i in 0.. {
        bytes.clear();
        let read = (reader.read_until(b'\n', &mut bytes))
            .with_context(|| format!("reading {}", a.log.display()))?;
        if read == 0 {
            break;
        }
        // A line that is not UTF-8 is rejected on its own, as replay does; the rest is read.
        let Ok(line) = std::str::from_utf8(&bytes) else {
            rejected += 1;
            eprintln!("frictiond: {}:{}: not UTF-8 text", a.log.display(), i + 1);
            continue;
        };
        let line = line.strip_suffix('\n').unwrap_or(line);
        let line = line.strip_suffix('\r').unwrap_or(line);
        let r = match parse_line(line) {
            Ok(LogLine::Frame(r)) => r,
            Ok(LogLine::NotAFrame) => continue,
            Err(e) => {
                rejected += 1;
                eprintln!("frictiond: {}:{}: {e}", a.log.display(), i + 1);
                continue;
            }
        };
        // Remote, error and CAN XL frames carry no signals (replay passes over them too).
        if !matches!(r.frame.kind, FrameKind::Data | FrameKind::Fd) {
            continue;
        }
        let Some(m) = db.message_by_id(r.frame.id, r.frame.extended) else {
            continue;
        };
        if !a.messages.is_empty() && !a.messages.iter().any(|name| m.is_named(name)) {
            continue;
        }
        let data = r.frame.data();
        if data.len() != m.size {
            rejected += 1;
            let why = Rejected {
                message: m,
                reason: RejectReason::WrongLength {
                    len: data.len(),
                    expected: m.size,
                },
            };
            eprintln!("frictiond: {}:{}: {why}", a.log.display(), i + 1);
            continue;
        }
        decoded += 1;
        let csv_time = match &mut out {
            Output::Text(w) => {
                write!(w, "({:.6}) {} {}:", r.time, r.interface, m.name)?;
                String::new()
            }
            Output::Csv(_) => format!("{:.6}", r.time),
        };
        for (k, s) in m.signals.iter().enumerate() {
            if !m.signal_present(k, data) {
                continue;
            }
            let v = s.decode(data).unwrap_or(f64::NAN);
            match &mut out {
                Output::Csv(w) => w.write_record([
                    csv_time.as_str(),
                    r.interface,
                    &m.name,
                    &s.name,
                    &v.to_string(),
                    &s.unit,
                ])?,
                Output::Text(w) if s.unit.is_empty() => write!(w, " {}={v}", s.name)?,
                Output::Text(w) => write!(w, " {}={v} {}", s.name, s.unit)?,
            }
        }
        if let Output::Text(w) = &mut out {
            writeln!(w)?;
        }
    }
    match &mut out {
        Output::Text(w) => w.flush()?,
        Output::Csv(w) => w.flush()?,
    }
    eprintln!("frictiond: decoded {decoded} frames, rejected {rejected}");
    Ok(())
}
