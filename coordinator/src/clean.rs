//! `coordinator clean [--dry-run]`: removes the iceoryx2 files of runs whose processes are
//! all gone (see `transport_ipc::sweep`), and the sweep every coordinator start does.

use anyhow::{Context, Result};
use transport_ipc::sweep::{self, Swept, Verdict};

#[derive(clap::Args, Debug, Clone)]
pub struct CleanArgs {
    /// Only say what would be removed.
    #[arg(long)]
    pub dry_run: bool,
}

/// One line about one run.
fn line(s: &Swept, dry_run: bool) -> String {
    match (&s.verdict, &s.error) {
        (Verdict::Live(why), _) => format!("kept    {} ({} files): {why}", s.prefix, s.files),
        (Verdict::Stale(why), Some(e)) => {
            format!("FAILED  {} ({} files): {why}; {e}", s.prefix, s.files)
        }
        (Verdict::Stale(why), None) if dry_run => {
            format!("would remove {} ({} files): {why}", s.prefix, s.files)
        }
        (Verdict::Stale(why), None) => {
            format!(
                "removed {} ({} of {} files): {why}",
                s.prefix, s.removed, s.files
            )
        }
    }
}

/// `coordinator clean`.
pub fn run(args: CleanArgs) -> Result<()> {
    let swept = sweep::sweep(args.dry_run).context("sweeping stale iceoryx2 files")?;
    let stale: Vec<&Swept> = swept
        .iter()
        .filter(|s| matches!(s.verdict, Verdict::Stale(_)))
        .collect();
    for s in &swept {
        println!("{}", line(s, args.dry_run));
    }
    let removed: usize = stale.iter().map(|s| s.removed).sum();
    let failed = stale.iter().filter(|s| s.error.is_some()).count();
    if args.dry_run {
        println!(
            "{} runs found: {} stale (would remove {} files), {} kept",
            swept.len(),
            stale.len(),
            stale.iter().map(|s| s.files).sum::<usize>(),
            swept.len() - stale.len()
        );
    } else {
        println!(
            "{} runs found: {} stale ({removed} files removed), {} kept",
            swept.len(),
            stale.len(),
            swept.len() - stale.len()
        );
    }
    if failed > 0 {
        anyhow::bail!("{failed} stale runs could not be removed (see above)");
    }
    Ok(())
}

/// The sweep at a coordinator's start: logs every run it removed (and any failure); a
/// failure does not stop the command.
pub fn sweep_at_start() {
    match sweep::sweep(false) {
        Ok(swept) => {
            for s in swept
                .iter()
                .filter(|s| matches!(s.verdict, Verdict::Stale(_)))
            {
                tracing::warn!("stale iceoryx2 files: {}", line(s, false));
            }
        }
        Err(e) => tracing::warn!(error = %e, "the sweep of stale iceoryx2 files failed"),
    }
}
