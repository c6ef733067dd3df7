//! `frictiond reproduce`: the paper's tests, printed beside the paper's numbers.

pub fn run(seed: u64, noise: bool) -> anyhow::Result<()> {
    let report = frictiond::reproduce::run_all(seed, noise);
    print!("{report}");
    Ok(())
}
