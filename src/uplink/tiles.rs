//! The cloud side: valid records aggregated into road tiles, for `frictiond map`.
//!
//! A tile is a geohash cell (precision 7 by default: about 150 m × 150 m at mid latitudes)
//! and a heading bucket (8 by default, 45° each), so the two directions of a road, and two
//! roads crossing, are kept apart. A tile's μ is the mean of its records' μ weighted by their
//! confidence and by their age: a record's weight halves every `half_life_s` before the tile's
//! newest record. The sums are kept decayed to the newest time, so adding a record is O(1)
//! whatever its order of arrival. Records that are not valid, or have no position or μ, are
//! counted and skipped.

use std::collections::HashMap;
use std::fmt::Write as _;

use geohash::Coord;

use super::record::Record;

/// How tiles are cut and how fast records age.
#[derive(Debug, Clone, Copy)]
pub struct TileSpec {
    /// Geohash characters (1–12).
    pub precision: usize,
    /// Heading buckets around the compass.
    pub heading_buckets: u16,
    pub half_life_s: f64,
}

impl Default for TileSpec {
    fn default() -> Self {
        TileSpec {
            precision: 7,
            heading_buckets: 8,
            half_life_s: 3600.0,
        }
    }
}

/// A tile's key: its cell and heading bucket (None: records without a heading).
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct TileKey {
    pub geohash: String,
    pub heading_bucket: Option<u16>,
}

/// What a tile has gathered.
#[derive(Debug, Clone, Copy, Default)]
pub struct Tile {
    /// Σ w, Σ w·μ, decayed to `newest`.
    weight: f64,
    weighted_mu: f64,
    /// The newest record's time.
    newest: f64,
    pub records: u64,
}

impl Tile {
    pub fn mu(&self) -> Option<f64> {
        (self.weight > 0.0).then(|| self.weighted_mu / self.weight)
    }

    /// Σ of the records' decayed weights.
    pub fn weight(&self) -> f64 {
        self.weight
    }

    pub fn newest(&self) -> f64 {
        self.newest
    }

    fn add(&mut self, time: f64, mu: f64, weight: f64, half_life: f64) {
        let decay = |dt: f64| 0.5f64.powf(dt / half_life);
        if self.records == 0 || time >= self.newest {
            let d = if self.records == 0 {
                1.0
            } else {
                decay(time - self.newest)
            };
            self.weight = self.weight * d + weight;
            self.weighted_mu = self.weighted_mu * d + weight * mu;
            self.newest = time;
        } else {
            let w = weight * decay(self.newest - time);
            self.weight += w;
            self.weighted_mu += w * mu;
        }
        self.records += 1;
    }
}

/// Why a record did not go into a tile.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Skipped {
    pub not_valid: u64,
    pub no_position: u64,
    pub no_mu: u64,
}

/// The map: tiles by key.
#[derive(Debug, Default)]
pub struct Tiles {
    pub spec: TileSpec,
    pub tiles: HashMap<TileKey, Tile>,
    pub used: u64,
    pub skipped: Skipped,
}

impl Tiles {
    pub fn new(spec: TileSpec) -> Tiles {
        Tiles {
            spec,
            ..Tiles::default()
        }
    }

    /// Adds one record (or counts why not).
    pub fn add(&mut self, r: &Record) {
        if !r.valid {
            self.skipped.not_valid += 1;
            return;
        }
        let Some(p) = r.position else {
            self.skipped.no_position += 1;
            return;
        };
        let (Some(mu), Some(confidence)) = (r.mu, r.confidence) else {
            self.skipped.no_mu += 1;
            return;
        };
        let Ok(geohash) = geohash::encode(Coord { x: p.lon, y: p.lat }, self.spec.precision) else {
            self.skipped.no_position += 1;
            return;
        };
        let n = f64::from(self.spec.heading_buckets.max(1));
        let heading_bucket = p
            .heading_deg
            .filter(|h| h.is_finite())
            .map(|h| ((h.rem_euclid(360.0) / 360.0 * n) as u16).min(self.spec.heading_buckets - 1));
        self.tiles
            .entry(TileKey {
                geohash,
                heading_bucket,
            })
            .or_default()
            .add(
                r.time,
                mu,
                confidence.clamp(0.0, 1.0),
                self.spec.half_life_s,
            );
        self.used += 1;
    }

    /// The tiles as GeoJSON: a Polygon per tile (its geohash cell), with μ and its support.
    pub fn geojson(&self) -> serde_json::Value {
        let width = 360.0 / f64::from(self.spec.heading_buckets.max(1));
        let features: Vec<serde_json::Value> = self
            .sorted()
            .into_iter()
            .filter_map(|(k, t)| {
                let bbox = geohash::decode_bbox(&k.geohash).ok()?;
                let (lo, hi) = (bbox.min(), bbox.max());
                let ring = [
                    [lo.x, lo.y],
                    [hi.x, lo.y],
                    [hi.x, hi.y],
                    [lo.x, hi.y],
                    [lo.x, lo.y],
                ];
                Some(serde_json::json!({
                    "type": "Feature",
                    "geometry": {"type": "Polygon", "coordinates": [ring]},
                    "properties": {
                        "geohash": k.geohash,
                        "heading_from_deg": k.heading_bucket.map(|b| f64::from(b) * width),
                        "heading_to_deg": k.heading_bucket.map(|b| f64::from(b + 1) * width),
                        "mu": t.mu(),
                        "weight": t.weight,
                        "records": t.records,
                        "newest": t.newest,
                    }
                }))
            })
            .collect();
        serde_json::json!({"type": "FeatureCollection", "features": features})
    }

    /// A plain SVG map: each tile a rectangle coloured by μ (red slippery, green grippy), in an
    /// equirectangular projection of the tiles' extent, with a legend.
    pub fn svg(&self) -> String {
        let cells: Vec<(f64, f64, f64, f64, f64)> = self
            .sorted()
            .into_iter()
            .filter_map(|(k, t)| {
                let b = geohash::decode_bbox(&k.geohash).ok()?;
                Some((b.min().x, b.min().y, b.max().x, b.max().y, t.mu()?))
            })
            .collect();
        let (w, h, margin) = (800.0, 600.0, 40.0);
        let mut svg = format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{}\" \
             font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n",
            h + 40.0
        );
        if let Some(first) = cells.first() {
            let (mut x0, mut y0, mut x1, mut y1) = (first.0, first.1, first.2, first.3);
            for c in &cells {
                x0 = x0.min(c.0);
                y0 = y0.min(c.1);
                x1 = x1.max(c.2);
                y1 = y1.max(c.3);
            }
            // Longitude shrinks with latitude: keep the map's proportions.
            let aspect = ((y0 + y1) / 2.0).to_radians().cos();
            let scale = ((w - 2.0 * margin) / ((x1 - x0) * aspect).max(1e-9))
                .min((h - 2.0 * margin) / (y1 - y0).max(1e-9));
            for (cx0, cy0, cx1, cy1, mu) in &cells {
                let x = margin + (cx0 - x0) * aspect * scale;
                let y = margin + (y1 - cy1) * scale;
                let _ = writeln!(
                    svg,
                    "<rect x=\"{x:.1}\" y=\"{y:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"{}\" fill-opacity=\"0.6\"><title>μ {mu:.2}</title></rect>",
                    ((cx1 - cx0) * aspect * scale).max(1.0),
                    ((cy1 - cy0) * scale).max(1.0),
                    colour(*mu)
                );
            }
        }
        for i in 0..=10 {
            let mu = 0.1 * f64::from(i);
            let _ = writeln!(
                svg,
                "<rect x=\"{}\" y=\"{h}\" width=\"40\" height=\"14\" fill=\"{}\"/><text x=\"{}\" y=\"{}\">{mu:.1}</text>",
                margin + f64::from(i) * 50.0,
                colour(mu),
                margin + f64::from(i) * 50.0 + 8.0,
                h + 30.0
            );
        }
        let _ = writeln!(
            svg,
            "<text x=\"{margin}\" y=\"20\">road friction μ, {} tiles</text>\n</svg>",
            cells.len()
        );
        svg
    }

    fn sorted(&self) -> Vec<(&TileKey, &Tile)> {
        let mut v: Vec<_> = self.tiles.iter().collect();
        v.sort_by(|a, b| a.0.cmp(b.0));
        v
    }
}

/// Red at μ 0.1, yellow at 0.5, green at 0.9 and above.
fn colour(mu: f64) -> String {
    let f = ((mu - 0.1) / 0.8).clamp(0.0, 1.0);
    let (r, g) = if f < 0.5 {
        (255.0, 510.0 * f)
    } else {
        (510.0 * (1.0 - f), 255.0)
    };
    format!("rgb({},{},0)", r as u8, g as u8)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gateway::pipeline::Status;
    use crate::uplink::record::Position;

    fn record(time: f64, mu: f64, confidence: f64, heading: f64) -> Record {
        let mut r = Record::new("c", 0, time, Status::Ok, None, None);
        r.mu = Some(mu);
        r.confidence = Some(confidence);
        r.position = Some(Position {
            lat: 57.70887,
            lon: 11.97456,
            accuracy_m: None,
            heading_deg: Some(heading),
            speed_mps: None,
            mode: 3,
        });
        r
    }

    #[test]
    fn a_tile_weights_by_confidence_and_halves_with_each_half_life_in_any_order() {
        let spec = TileSpec {
            half_life_s: 100.0,
            ..TileSpec::default()
        };
        for order in [[0, 1], [1, 0]] {
            let records = [record(0.0, 0.3, 1.0, 10.0), record(100.0, 0.9, 0.5, 20.0)];
            let mut tiles = Tiles::new(spec);
            for i in order {
                tiles.add(&records[i]);
            }
            assert_eq!(tiles.tiles.len(), 1, "one cell, one heading bucket");
            let t = tiles.tiles.values().next().unwrap();
            // Weights 1·½ (one half-life old) and 0.5: μ = (0.5·0.3 + 0.5·0.9) / 1.
            assert!((t.mu().unwrap() - 0.6).abs() < 1e-12, "{t:?}");
            assert!((t.weight() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn opposite_headings_and_invalid_records_are_kept_apart() {
        let mut tiles = Tiles::new(TileSpec::default());
        tiles.add(&record(0.0, 0.3, 1.0, 90.0));
        tiles.add(&record(0.0, 0.8, 1.0, 270.0));
        let mut invalid = record(0.0, 0.1, 1.0, 90.0);
        invalid.valid = false;
        tiles.add(&invalid);
        let mut nowhere = record(0.0, 0.1, 1.0, 90.0);
        nowhere.position = None;
        tiles.add(&nowhere);
        assert_eq!(tiles.tiles.len(), 2);
        assert_eq!(tiles.used, 2);
        assert_eq!(
            tiles.skipped,
            Skipped {
                not_valid: 1,
                no_position: 1,
                no_mu: 0
            }
        );
        let json = tiles.geojson();
        assert_eq!(json["features"].as_array().unwrap().len(), 2);
        assert!(tiles.svg().contains("2 tiles"));
    }
}
