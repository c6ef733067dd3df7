//! A gpsd client: its JSON protocol over TCP. After `?WATCH={"enable":true,"json":true}` gpsd
//! streams one JSON object a line; the TPV ("time-position-velocity") reports carry the fix.
//! The latest fix is kept in a [`watch`] channel for the record builder; a report without a
//! fix (mode 0 or 1), or a lost connection, clears it, so no record carries a stale position.
//! The connection is retried with backoff; gpsd being away is logged once per episode.

use std::time::Duration;

use serde::Deserialize;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;
use tokio::sync::watch;
use tracing::{info, warn};

use super::record::Position;

/// The fields of a TPV report the uplink uses (gpsd's names; every one may be missing).
#[derive(Debug, Deserialize)]
struct Report {
    class: String,
    #[serde(default)]
    mode: u8,
    lat: Option<f64>,
    lon: Option<f64>,
    eph: Option<f64>,
    epx: Option<f64>,
    epy: Option<f64>,
    track: Option<f64>,
    speed: Option<f64>,
}

/// The position in one line from gpsd: `Some(Some(_))` a fix, `Some(None)` a TPV without a
/// fix, `None` a line that is not a TPV report.
pub fn parse_line(line: &str) -> Option<Option<Position>> {
    let r: Report = serde_json::from_str(line).ok()?;
    if r.class != "TPV" {
        return None;
    }
    let (Some(lat), Some(lon)) = (r.lat, r.lon) else {
        return Some(None);
    };
    if r.mode < 2 || !lat.is_finite() || !lon.is_finite() {
        return Some(None);
    }
    let accuracy_m = r.eph.or(match (r.epx, r.epy) {
        (Some(x), Some(y)) => Some(x.max(y)),
        _ => None,
    });
    Some(Some(Position {
        lat,
        lon,
        accuracy_m,
        heading_deg: r.track,
        speed_mps: r.speed,
        mode: r.mode,
    }))
}

const FIRST_DELAY: Duration = Duration::from_millis(500);
const MAX_DELAY: Duration = Duration::from_secs(10);

/// Follows gpsd at `address` (`HOST:PORT`) forever, keeping `fix` current.
pub async fn follow(address: String, fix: watch::Sender<Option<Position>>) {
    let mut delay = FIRST_DELAY;
    let mut down_logged = false;
    loop {
        let mut reported = false;
        let e = session(&address, &fix, &mut reported).await;
        fix.send_replace(None);
        if reported {
            // It worked for a while: the next try comes soon, and a new outage is logged.
            delay = FIRST_DELAY;
            down_logged = false;
        }
        if !down_logged {
            warn!(gpsd = %address, error = %e, "uplink: gpsd unreachable; records carry no position until it is back (retrying with backoff)");
            down_logged = true;
        }
        tokio::time::sleep(delay).await;
        delay = (delay * 2).min(MAX_DELAY);
    }
}

/// One connection: watch, then read reports until it fails; `reported` is set once a TPV
/// report came.
async fn session(
    address: &str,
    fix: &watch::Sender<Option<Position>>,
    reported: &mut bool,
) -> std::io::Error {
    let run = async {
        let mut stream = TcpStream::connect(address).await?;
        stream
            .write_all(b"?WATCH={\"enable\":true,\"json\":true}\n")
            .await?;
        let mut lines = BufReader::new(stream).lines();
        while let Some(line) = lines.next_line().await? {
            if let Some(position) = parse_line(&line) {
                if !*reported {
                    info!(gpsd = %address, fix = position.is_some(), "uplink: gpsd reports");
                    *reported = true;
                }
                fix.send_replace(position);
            }
        }
        Ok::<(), std::io::Error>(())
    };
    match run.await {
        Ok(()) => std::io::Error::new(
            std::io::ErrorKind::UnexpectedEof,
            "gpsd closed the connection",
        ),
        Err(e) => e,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tpv_report_gives_the_fix_with_its_accuracy() {
        // As gpsd 3.22 writes it.
        let line = r#"{"class":"TPV","device":"/dev/pts/1","mode":3,"time":"2026-12-14T01:00:00.000Z","ept":0.005,"lat":57.708870000,"lon":11.974560000,"altHAE":12.0,"epx":3.1,"epy":4.2,"track":90.5,"speed":13.4}"#;
        let p = parse_line(line).unwrap().unwrap();
        assert_eq!((p.lat, p.lon, p.mode), (57.70887, 11.97456, 3));
        assert_eq!(p.accuracy_m, Some(4.2));
        assert_eq!((p.heading_deg, p.speed_mps), (Some(90.5), Some(13.4)));
    }

    #[test]
    fn no_fix_and_other_classes_are_told_apart() {
        assert_eq!(parse_line(r#"{"class":"TPV","mode":1}"#), Some(None));
        assert_eq!(parse_line(r#"{"class":"VERSION","release":"3.22"}"#), None);
        assert_eq!(parse_line("not json"), None);
    }
}
