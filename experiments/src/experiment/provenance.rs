//! Where an experiment's numbers come from: the commit of the source tree it ran in,
//! whether that tree had uncommitted changes, and the exact command.

use std::path::Path;
use std::process::Command;

/// The commit and dirty flag of the git work tree at `dir` (`None` outside one, or
/// without git).
pub fn git_state(dir: &Path) -> Option<(String, bool)> {
    let out = Command::new("git")
        .args(["rev-parse", "HEAD"])
        .current_dir(dir)
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    let commit = String::from_utf8_lossy(&out.stdout).trim().to_string();
    // Dirty: tracked files changed (untracked files, such as run outputs, do not count).
    let st = Command::new("git")
        .args(["status", "--porcelain", "--untracked-files=no"])
        .current_dir(dir)
        .output()
        .ok()?;
    Some((commit, !st.stdout.is_empty()))
}

/// A shell word, quoted when it needs to be.
pub fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=,:+@%".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// The command line this process was started with, as a shell would take it back.
pub fn command_line() -> String {
    std::env::args()
        .map(|a| shell_quote(&a))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The commit the binary was built from and whether that tree had uncommitted changes
/// (recorded by `build.rs`).
pub fn build_state() -> (&'static str, bool) {
    (
        env!("SRMR_BUILD_COMMIT"),
        env!("SRMR_BUILD_DIRTY") == "true",
    )
}

/// The provenance lines of `experiment.txt`: the commit the binary was built from (the
/// code that made the numbers), the work tree's commit at run time when it differs, and
/// the exact command.
pub fn lines(settings: &str) -> String {
    let cwd = std::env::current_dir().unwrap_or_else(|_| ".".into());
    let (built, built_dirty) = build_state();
    let mut git = format!(
        "commit: {built}{}\n",
        if built_dirty {
            " (dirty: built with uncommitted changes)"
        } else {
            ""
        }
    );
    match git_state(&cwd) {
        Some((c, dirty)) if c != built || dirty => git.push_str(&format!(
            "work tree at run time: {c}{} (differs from the build)\n",
            if dirty {
                ", with uncommitted changes"
            } else {
                ""
            }
        )),
        Some(_) => {}
        None => git.push_str("work tree at run time: not a git work tree\n"),
    }
    format!(
        "{git}command: {}\nsettings: {settings}\nworking directory: {}\n",
        command_line(),
        cwd.display()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_are_quoted_only_when_needed() {
        assert_eq!(shell_quote("--runs"), "--runs");
        assert_eq!(shell_quote("4,6"), "4,6");
        assert_eq!(shell_quote("a b"), "'a b'");
        assert_eq!(shell_quote("it's"), "'it'\\''s'");
        assert_eq!(shell_quote(""), "''");
    }

    #[test]
    fn this_repository_has_a_commit() {
        let here = Path::new(env!("CARGO_MANIFEST_DIR"));
        if let Some((c, _)) = git_state(here) {
            assert_eq!(c.len(), 40, "{c}");
        }
        assert!(lines("x").contains("command: "));
        let (built, _) = build_state();
        assert!(built == "unknown" || built.len() == 40, "{built}");
    }
}
