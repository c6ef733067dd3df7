//! Subcommand implementations: argument handling and I/O around the library. The library's
//! errors are typed and know no files; here each gets the file (and line) it is about.

pub mod calibrate;
pub mod check;
pub mod decode;
pub mod demo;
pub mod estimate;
pub mod map;
pub mod replay;
pub mod reproduce;
pub mod run;
pub mod simulate;

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use anyhow::Context;
use frictiond::can::dbc::Database;
use frictiond::config::{Config, ConfigFile};
use frictiond::gateway::pipeline::Pipeline;

/// `frictiond run`'s arguments.
#[derive(clap::Args)]
pub struct RunArgs {
    #[arg(long)]
    pub config: PathBuf,
    /// Override the config's can.interface.
    #[arg(long)]
    pub interface: Option<String>,
    /// Where the learnt calibration is kept across restarts (default: $STATE_DIRECTORY, which
    /// systemd's StateDirectory= sets; without either, nothing is learnt or kept).
    #[arg(long)]
    pub state_dir: Option<PathBuf>,
    /// Step the estimator on each frame of this input's message and send the output right
    /// after the step, instead of on the fixed tick (overrides the config's output.step_on).
    #[arg(long, value_name = "INPUT")]
    pub step_on: Option<frictiond::config::StepOn>,
}

/// The config file, or the paper's defaults.
pub fn load_config(path: Option<&Path>) -> anyhow::Result<Config> {
    Ok(match path {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    })
}

/// The file a path names, with `.`, `..` and symbolic links resolved (a file not created yet
/// by its directory's): how two outputs not yet written are told apart, which `./a.csv` and
/// `a.csv` as text are not.
pub fn file_identity(path: &Path) -> PathBuf {
    if let Ok(p) = path.canonicalize() {
        return p;
    }
    let parent = (path.parent())
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    match (parent.canonicalize(), path.file_name()) {
        (Ok(dir), Some(name)) => dir.join(name),
        _ => std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf()),
    }
}

/// Whether `a` and `b` are one existing regular file (the same device and inode: a symbolic
/// or hard link, `./a.log` or an absolute path alike). Devices and pipes (`/dev/stdout`,
/// `/dev/null`) are never, and a file not created yet cannot be an input.
pub fn same_file(a: &Path, b: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(a), Ok(b)) => a.is_file() && b.is_file() && (a.dev(), a.ino()) == (b.dev(), b.ino()),
        _ => false,
    }
}

/// An error if `output` is the same file as `input`: creating it would empty the input
/// before it is read.
pub fn refuse_overwriting(input: &Path, output: &Path, what: &str) -> anyhow::Result<()> {
    if same_file(input, output) {
        anyhow::bail!(
            "{}: {what} would overwrite the input {}",
            output.display(),
            input.display()
        );
    }
    Ok(())
}

/// A duration option in seconds (clap's `value_parser`): a finite number from 0 to a year,
/// so that it is a `Duration` (`inf`, `nan` and negative values are errors, not panics).
pub fn seconds(text: &str) -> Result<f64, String> {
    const YEAR: f64 = 365.0 * 86_400.0;
    let s: f64 = text.parse().map_err(|e| format!("{e}"))?;
    if (0.0..=YEAR).contains(&s) {
        Ok(s)
    } else {
        Err(format!("must be 0 to {YEAR} s, got {s}"))
    }
}

pub fn create(path: &Path) -> anyhow::Result<BufWriter<File>> {
    let f = File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    Ok(BufWriter::new(f))
}

/// The config, its DBC(s) and the pipeline built from them: what `run`, `replay` and `check`
/// start from. Every error names the file, and the line of the config key it is about.
pub fn load_gateway(config_path: &Path) -> anyhow::Result<(Config, Pipeline)> {
    let file = ConfigFile::load(config_path)?;
    let pipeline = build_gateway(&file, &file.config, config_path)?;
    Ok((file.config, pipeline))
}

/// The pipeline of `config`, which is `file`'s config or one made from it (with learnt
/// values applied); errors name `file`'s lines.
pub fn build_gateway(
    file: &ConfigFile,
    config: &Config,
    config_path: &Path,
) -> anyhow::Result<Pipeline> {
    let dbc = config.dbc_path(config_path).ok_or_else(|| {
        anyhow::anyhow!(
            "{}: a [can] table with interface and dbc is needed",
            file.at("can")
        )
    })?;
    let db = Database::load(&dbc)?;
    let output_db = config
        .output_dbc_path(config_path)
        .map(|p| Database::load(&p))
        .transpose()?;
    Pipeline::new(config, db, output_db.as_ref())
        .map_err(|e| anyhow::anyhow!("{}: {e}", file.at(&e.key())))
}

/// The rows of a `simulate` CSV, which must have its `mu_true` column.
pub fn read_truth(path: &Path) -> anyhow::Result<Vec<frictiond::trace::SensorSample>> {
    let file = File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    let samples = frictiond::trace::read_samples(path, std::io::BufReader::new(file))?;
    anyhow::ensure!(
        samples.iter().any(|s| s.mu_true.is_some()),
        "{}: no mu_true column (the truth is a `frictiond simulate` CSV)",
        path.display()
    );
    Ok(samples)
}
