//! The record the uplink publishes: one JSON object per MQTT message, schema 1
//! (docs/uplink.md describes every field). Consumers check `schema` first; a new field that old
//! readers may ignore keeps the number, a change of meaning or a removal bumps it.

use serde::{Deserialize, Serialize};

use crate::estimator::Estimate;
use crate::gateway::pipeline::Status;

/// The schema number written in every record.
pub const SCHEMA: u32 = 1;

/// One published estimate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Record {
    pub schema: u32,
    pub vehicle_id: String,
    /// Per vehicle, from 0, kept across restarts (the queue stores it): a consumer sees
    /// duplicates (at-least-once delivery) and gaps (records the queue dropped) by it.
    pub seq: u64,
    /// When the estimate was made: seconds since the Unix epoch, UTC (a replay: the log's
    /// timestamps).
    pub time: f64,
    /// From gpsd; null without a fix (or without gpsd).
    pub position: Option<Position>,
    /// The most probable μ (fused); null before the estimator's first step.
    pub mu: Option<f64>,
    pub mu_front: Option<f64>,
    pub mu_rear: Option<f64>,
    /// Bounds of μ: not estimated yet, so always absent; reserved for schema 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mu_lower: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mu_upper: Option<f64>,
    /// As the output frame's VALID: true only with status "ok".
    pub valid: bool,
    /// Why not valid: "ok", "not_excited", "input_stale" or "fault" (the output frame's
    /// STATUS).
    pub status: String,
    /// In [0, 1].
    pub confidence: Option<f64>,
}

/// A GNSS fix, as gpsd reports it (TPV).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Position {
    /// Degrees, WGS 84.
    pub lat: f64,
    pub lon: f64,
    /// Horizontal accuracy, m (95 %: gpsd's `eph`, else the larger of `epx`/`epy`); null when
    /// gpsd does not know it.
    pub accuracy_m: Option<f64>,
    /// Course over ground, degrees clockwise from true north.
    pub heading_deg: Option<f64>,
    /// Speed over ground, m/s.
    pub speed_mps: Option<f64>,
    /// 2 for a 2D fix, 3 for 3D.
    pub mode: u8,
}

/// The output status's name in records.
pub fn status_name(status: Status) -> &'static str {
    match status {
        Status::Ok => "ok",
        Status::NotExcited => "not_excited",
        Status::InputStale => "input_stale",
        Status::Fault => "fault",
    }
}

impl Record {
    pub fn new(
        vehicle_id: &str,
        seq: u64,
        time: f64,
        status: Status,
        estimate: Option<&Estimate>,
        position: Option<Position>,
    ) -> Record {
        Record {
            schema: SCHEMA,
            vehicle_id: vehicle_id.to_string(),
            seq,
            time,
            position,
            mu: estimate.map(|e| e.mu),
            mu_front: estimate.map(|e| e.mu_front),
            mu_rear: estimate.map(|e| e.mu_rear),
            mu_lower: None,
            mu_upper: None,
            valid: status == Status::Ok,
            status: status_name(status).to_string(),
            confidence: estimate.map(|e| e.confidence),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_is_the_documented_json() {
        let e = Estimate {
            mu: 0.5,
            mu_front: 0.48,
            mu_rear: 0.52,
            valid: true,
            confidence: 0.75,
            ..Estimate::default()
        };
        let position = Position {
            lat: 57.7,
            lon: 11.97,
            accuracy_m: Some(2.5),
            heading_deg: Some(90.0),
            speed_mps: Some(20.0),
            mode: 3,
        };
        let r = Record::new("car-7", 3, 1.5e9, Status::Ok, Some(&e), Some(position));
        let json: serde_json::Value = serde_json::to_value(&r).unwrap();
        assert_eq!(
            json,
            serde_json::json!({
                "schema": 1, "vehicle_id": "car-7", "seq": 3, "time": 1.5e9,
                "position": {"lat": 57.7, "lon": 11.97, "accuracy_m": 2.5, "heading_deg": 90.0,
                             "speed_mps": 20.0, "mode": 3},
                "mu": 0.5, "mu_front": 0.48, "mu_rear": 0.52, "valid": true, "status": "ok",
                "confidence": 0.75
            })
        );
        let back: Record = serde_json::from_value(json).unwrap();
        assert_eq!(back, r);
    }

    #[test]
    fn a_record_is_valid_only_with_status_ok() {
        let e = Estimate::default();
        let r = Record::new("c", 0, 0.0, Status::InputStale, Some(&e), None);
        assert!(!r.valid);
        assert_eq!(r.status, "input_stale");
        let r = Record::new("c", 0, 0.0, Status::NotExcited, None, None);
        assert_eq!((r.valid, r.mu), (false, None));
    }
}
