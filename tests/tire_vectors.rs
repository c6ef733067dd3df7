//! The MF 5.2 forward model against vectors computed independently from the paper's equations
//! (`tests/vectors/mf52.py`, Python, standard library only).

use frictiond::estimator::TireParams;

#[test]
fn forward_model_matches_independent_vectors() {
    let text = include_str!("vectors/mf52.csv");
    let mut n = 0;
    for (line, row) in text.lines().enumerate().skip(1) {
        let cols: Vec<&str> = row.split(',').collect();
        let num = |i: usize| cols[i].parse::<f64>().unwrap();
        let mut tire = TireParams::default();
        if cols[0] == "shifted" {
            tire.lambda_hy = 1.0;
            tire.lambda_vy = 1.0;
        }
        tire.inclination = num(4);
        let (alpha, mu, fz, expected) = (num(1), num(2), num(3), num(5));
        let got = tire.force(alpha, mu, fz);
        assert!(
            (got - expected).abs() <= 1e-9 * expected.abs().max(1.0),
            "mf52.csv line {}: alpha {alpha} mu {mu} fz {fz}: {got} vs {expected}",
            line + 1
        );
        n += 1;
    }
    assert!(n >= 672, "only {n} vectors");
}
