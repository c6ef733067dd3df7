//! A small SVG plot of μ over time: the estimate with its 5 % bounds as a band, the periods
//! where it is valid shaded, and the truth where it is known. Plain SVG text, viewable in any browser.

use std::fmt::Write;

use crate::estimator::Estimate;

const W: f64 = 900.0;
const H: f64 = 360.0;
const LEFT: f64 = 50.0;
const RIGHT: f64 = 20.0;
const TOP: f64 = 20.0;
const BOTTOM: f64 = 40.0;

/// The plot; `truth` is `(t, μ)` pairs.
pub fn mu_over_time(estimates: &[Estimate], truth: Option<&[(f64, f64)]>) -> String {
    let mut svg = String::new();
    let (t0, t1) = match (estimates.first(), estimates.last()) {
        (Some(a), Some(b)) if b.t > a.t => (a.t, b.t),
        _ => (0.0, 1.0),
    };
    let mu_max = estimates
        .iter()
        .map(|e| e.mu)
        .chain(truth.into_iter().flatten().map(|p| p.1))
        .fold(1.0f64, f64::max)
        .min(2.0);
    let x = |t: f64| LEFT + (t - t0) / (t1 - t0) * (W - LEFT - RIGHT);
    let y = |mu: f64| TOP + (1.0 - mu.clamp(0.0, mu_max) / mu_max) * (H - TOP - BOTTOM);
    let _ = writeln!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(svg, r#"<rect width="{W}" height="{H}" fill="white"/>"#);
    // Valid periods.
    let mut start = None;
    for (i, e) in estimates.iter().enumerate() {
        let end = i + 1 == estimates.len();
        match (e.valid && !end, start) {
            (true, None) => start = Some(e.t),
            (false, Some(s)) => {
                let _ = writeln!(
                    svg,
                    r##"<rect x="{:.1}" y="{TOP}" width="{:.1}" height="{:.1}" fill="#d8f0d8"/>"##,
                    x(s),
                    (x(e.t) - x(s)).max(0.5),
                    H - TOP - BOTTOM
                );
                start = None;
            }
            _ => {}
        }
    }
    // Axes and grid.
    for k in 0..=((mu_max * 10.0).round() as i32) {
        let mu = f64::from(k) / 10.0;
        if k % 2 == 0 {
            let _ = writeln!(
                svg,
                r##"<line x1="{LEFT}" x2="{:.1}" y1="{:.1}" y2="{:.1}" stroke="#ddd"/><text x="{:.1}" y="{:.1}" text-anchor="end">{mu:.1}</text>"##,
                W - RIGHT,
                y(mu),
                y(mu),
                LEFT - 6.0,
                y(mu) + 4.0
            );
        }
    }
    // Time ticks, relative to the first estimate (logs carry epoch or boot seconds).
    let span = t1 - t0;
    let step = [
        0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 30.0, 60.0, 120.0, 300.0, 600.0,
    ]
    .into_iter()
    .find(|s| span / s <= 12.0)
    .unwrap_or(3600.0);
    let mut tick = 0.0;
    while tick <= span + 1e-9 {
        let _ = writeln!(
            svg,
            r##"<line x1="{0:.1}" x2="{0:.1}" y1="{1:.1}" y2="{2:.1}" stroke="#999"/><text x="{0:.1}" y="{3:.1}" text-anchor="middle">{4}</text>"##,
            x(t0 + tick),
            H - BOTTOM,
            H - BOTTOM + 4.0,
            H - BOTTOM + 16.0,
            tick
        );
        tick += step;
    }
    let _ = writeln!(
        svg,
        r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">seconds from {t0:.3}; shaded: valid</text>"#,
        W / 2.0,
        H - 6.0
    );
    let line = |points: &mut dyn Iterator<Item = (f64, f64)>, colour: &str, name: &str| {
        let mut d = String::new();
        for (t, mu) in points {
            let _ = write!(d, "{:.1},{:.1} ", x(t), y(mu));
        }
        format!(
            r#"<polyline fill="none" stroke="{colour}" stroke-width="1.5" points="{d}"><title>{name}</title></polyline>"#
        )
    };
    // The band between the bounds: along the upper bound, back along the lower one.
    let mut band = String::new();
    for e in estimates {
        let _ = write!(band, "{:.1},{:.1} ", x(e.t), y(e.mu_upper));
    }
    for e in estimates.iter().rev() {
        let _ = write!(band, "{:.1},{:.1} ", x(e.t), y(e.mu_lower));
    }
    let _ = writeln!(
        svg,
        r##"<polygon fill="#1f5fbf" fill-opacity="0.15" stroke="none" points="{band}"><title>5 % bounds</title></polygon>"##
    );
    if let Some(truth) = truth {
        let _ = writeln!(svg, "{}", line(&mut truth.iter().copied(), "#999", "truth"));
    }
    let _ = writeln!(
        svg,
        "{}",
        line(&mut estimates.iter().map(|e| (e.t, e.mu)), "#1f5fbf", "mu")
    );
    let _ = writeln!(
        svg,
        r##"<text x="{:.1}" y="{:.1}" fill="#1f5fbf">estimated mu (band: 5 % bounds)</text>{}</svg>"##,
        LEFT + 10.0,
        TOP + 14.0,
        if truth.is_some() {
            format!(
                r##"<text x="{:.1}" y="{:.1}" fill="#999">truth</text>"##,
                LEFT + 260.0,
                TOP + 14.0
            )
        } else {
            String::new()
        }
    );
    svg
}
