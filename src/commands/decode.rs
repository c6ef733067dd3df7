//! `frictiond decode`: each frame's signals, decoded with frictiond's own codec (the job of
//! `cantools decode`).

use std::fs::File;
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;

use anyhow::Context;
use frictiond::can::dbc::Database;
use frictiond::can::log::{LogLine, parse_line};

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
    /// Write `time,interface,message,signal,value,unit` rows instead of text.
    #[arg(long)]
    csv: Option<PathBuf>,
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    let db = Database::load(&a.dbc)?;
    for name in &a.messages {
        anyhow::ensure!(
            db.message_by_name(name).is_some(),
            "{}: no message {name}",
            a.dbc.display()
        );
    }
    let log = File::open(&a.log).with_context(|| format!("cannot open {}", a.log.display()))?;
    let stdout = std::io::stdout();
    let mut out: Box<dyn Write> = match &a.csv {
        Some(p) => Box::new(super::create(p)?),
        None => Box::new(std::io::BufWriter::new(stdout.lock())),
    };
    if a.csv.is_some() {
        writeln!(out, "time,interface,message,signal,value,unit")?;
    }
    let (mut decoded, mut rejected) = (0u64, 0u64);
    for (i, line) in BufReader::new(log).lines().enumerate() {
        let line = line?;
        let r = match parse_line(&line) {
            Ok(LogLine::Frame(r)) => r,
            Ok(LogLine::NotAFrame) => continue,
            Err(e) => {
                rejected += 1;
                eprintln!("frictiond: {}:{}: {e}", a.log.display(), i + 1);
                continue;
            }
        };
        let Some(m) = db.message_by_id(r.frame.id, r.frame.extended) else {
            continue;
        };
        if !a.messages.is_empty() && !a.messages.contains(&m.name) {
            continue;
        }
        let data = r.frame.data();
        if data.len() != m.size {
            rejected += 1;
            eprintln!(
                "frictiond: {}:{}: {m}: {} bytes, the DBC says {}",
                a.log.display(),
                i + 1,
                data.len(),
                m.size
            );
            continue;
        }
        decoded += 1;
        if a.csv.is_none() {
            write!(out, "({:.6}) {} {}:", r.time, r.interface, m.name)?;
        }
        for (k, s) in m.signals.iter().enumerate() {
            if !m.signal_present(k, data) {
                continue;
            }
            let v = s.decode(data).unwrap_or(f64::NAN);
            match a.csv {
                Some(_) => writeln!(
                    out,
                    "{:.6},{},{},{},{v},{}",
                    r.time, r.interface, m.name, s.name, s.unit
                )?,
                None => write!(
                    out,
                    " {}={v}{}",
                    s.name,
                    if s.unit.is_empty() {
                        String::new()
                    } else {
                        format!(" {}", s.unit)
                    }
                )?,
            }
        }
        if a.csv.is_none() {
            writeln!(out)?;
        }
    }
    out.flush()?;
    eprintln!("frictiond: decoded {decoded} frames, rejected {rejected}");
    Ok(())
}
