//! Output folders that cannot be destroyed by accident.
//!
//! Every folder handoff writes (a dataset, a training run, labels, an evaluation, an
//! experiment) carries a marker file, [`MARKER_FILE`], that says which [`OutputKind`] it is.
//! A command that writes a folder first takes an [`OutputLock`] on it (an exclusive lock file
//! beside it, `.NAME.lock`, holding the writer's PID), so two writers into one folder get a
//! clear "being written by PID …" error instead of one output vanishing. `--overwrite`
//! replaces only a folder whose marker names the same kind, and never one that is also an
//! input of the same command ([`check_replaceable`]).
//!
//! ```
//! use handoff_core::output::{check_replaceable, OutputKind, OutputLock};
//! let tmp = tempfile::tempdir().unwrap();
//! let out = tmp.path().join("run");
//! let lock = OutputLock::acquire(&out).unwrap();
//! assert!(OutputLock::acquire(&out).is_err()); // a second writer is refused
//! std::fs::create_dir(&out).unwrap();
//! OutputKind::Run.mark(&out).unwrap();
//! check_replaceable(&out, OutputKind::Run, &[]).unwrap();
//! assert!(check_replaceable(&out, OutputKind::Dataset, &[]).is_err());
//! drop(lock);
//! ```
use crate::error::{CoreError, Result};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The marker file in the root of every folder handoff writes.
pub const MARKER_FILE: &str = "handoff_output.json";

/// What kind of folder handoff wrote.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OutputKind {
    /// A dataset (collected, imported or labeled).
    Dataset,
    /// A training run folder.
    Run,
    /// An evaluation folder (rollout records, GIFs).
    Eval,
    /// An experiment folder.
    Experiment,
}

/// The marker file's contents.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Marker {
    kind: OutputKind,
    written_by: String,
}

impl OutputKind {
    /// Writes the marker file into `dir` (deterministic bytes: no time, no PID).
    pub fn mark(self, dir: &Path) -> Result<()> {
        let marker = Marker {
            kind: self,
            written_by: format!("handoff {}", env!("CARGO_PKG_VERSION")),
        };
        let path = dir.join(MARKER_FILE);
        let text = serde_json::to_string_pretty(&marker).map_err(|source| CoreError::Json {
            path: path.clone(),
            source,
        })?;
        crate::media::write_atomic(&path, text.as_bytes())
    }

    /// The kind recorded in `dir`'s marker file; `None` when there is none.
    pub fn of(dir: &Path) -> Result<Option<OutputKind>> {
        let path = dir.join(MARKER_FILE);
        let text = match std::fs::read_to_string(&path) {
            Ok(text) => text,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(CoreError::io(&path, e)),
        };
        let marker: Marker =
            serde_json::from_str(&text).map_err(|source| CoreError::Json { path, source })?;
        Ok(Some(marker.kind))
    }

    /// The word users see for this kind.
    pub fn name(self) -> &'static str {
        match self {
            OutputKind::Dataset => "dataset",
            OutputKind::Run => "training run",
            OutputKind::Eval => "evaluation",
            OutputKind::Experiment => "experiment",
        }
    }
}

/// What to do when an output folder already exists.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OnExisting {
    /// Refuse with an error (the default).
    #[default]
    Refuse,
    /// Replace it, if handoff wrote it as the same kind and it is not an input.
    Overwrite,
    /// Continue what it holds (training runs).
    Resume,
}

/// Refuses to replace `out` unless it is missing or a folder handoff wrote as `kind`, and
/// unless it is none of `inputs`, nor inside one, nor holds one.
pub fn check_replaceable(out: &Path, kind: OutputKind, inputs: &[&Path]) -> Result<()> {
    check_not_input(out, inputs)?;
    if !out.exists() {
        return Ok(());
    }
    if !out.is_dir() {
        return Err(CoreError::NotOutput {
            path: out.into(),
            reason: "it is a file, not a folder handoff wrote".into(),
        });
    }
    match OutputKind::of(out)? {
        Some(found) if found == kind => Ok(()),
        Some(found) => Err(CoreError::NotOutput {
            path: out.into(),
            reason: format!("it holds a {}, not a {}", found.name(), kind.name()),
        }),
        None => Err(CoreError::NotOutput {
            path: out.into(),
            reason: format!("it has no {MARKER_FILE}, so handoff did not write it"),
        }),
    }
}

/// Refuses an output path that is, contains or lies inside one of `inputs`.
pub fn check_not_input(out: &Path, inputs: &[&Path]) -> Result<()> {
    let out_abs = absolute(out);
    for input in inputs {
        let input_abs = absolute(input);
        if out_abs.starts_with(&input_abs) || input_abs.starts_with(&out_abs) {
            return Err(CoreError::OutputIsInput {
                output: out.into(),
                input: input.to_path_buf(),
            });
        }
    }
    Ok(())
}

/// `path` made absolute and, where it exists, with links resolved.
fn absolute(path: &Path) -> PathBuf {
    if let Ok(canonical) = path.canonicalize() {
        return canonical;
    }
    let parent = path.parent().filter(|p| !p.as_os_str().is_empty());
    match (parent.map(|p| p.canonicalize()), path.file_name()) {
        (Some(Ok(p)), Some(name)) => p.join(name),
        (None, Some(name)) => std::env::current_dir()
            .map(|d| d.join(name))
            .unwrap_or_else(|_| path.to_path_buf()),
        _ => std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf()),
    }
}

/// An exclusive claim on an output path while it is written; released on drop.
#[derive(Debug)]
pub struct OutputLock {
    path: PathBuf,
}

impl OutputLock {
    /// Claims `out` by creating `.NAME.lock` beside it exclusively. A lock left by a process
    /// that no longer runs is taken over; one held by a live process is an error naming it.
    pub fn acquire(out: &Path) -> Result<OutputLock> {
        let path = sibling(out, "lock")?;
        for _ in 0..2 {
            match create_exclusive(&path) {
                Ok(()) => return Ok(OutputLock { path }),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    match lock_holder(&path) {
                        Some(pid) if pid_alive(pid) => {
                            return Err(CoreError::BeingWritten {
                                path: out.into(),
                                pid,
                            })
                        }
                        _ => remove_stale(&path)?,
                    }
                }
                Err(e) => return Err(CoreError::io(&path, e)),
            }
        }
        Err(CoreError::BeingWritten {
            path: out.into(),
            pid: lock_holder(&path).unwrap_or(0),
        })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for OutputLock {
    fn drop(&mut self) {
        // Best effort: a lock left behind is recognised as stale by the next writer.
        let _ = std::fs::remove_file(&self.path);
    }
}

fn create_exclusive(path: &Path) -> std::io::Result<()> {
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(path)?;
    write!(file, "{}", std::process::id())
}

fn lock_holder(path: &Path) -> Option<u32> {
    std::fs::read_to_string(path).ok()?.trim().parse().ok()
}

fn remove_stale(path: &Path) -> Result<()> {
    match std::fs::remove_file(path) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(CoreError::io(path, e)),
    }
}

/// Whether a process with this PID runs on this machine.
pub fn pid_alive(pid: u32) -> bool {
    if pid == std::process::id() {
        return true;
    }
    #[cfg(unix)]
    {
        Path::new("/proc").join(pid.to_string()).exists() || !Path::new("/proc/self").exists()
    }
    #[cfg(not(unix))]
    {
        true
    }
}

/// `parent/.NAME.KIND`, a sibling of `out` on the same file system.
pub fn sibling(out: &Path, kind: &str) -> Result<PathBuf> {
    let name = out
        .file_name()
        .ok_or_else(|| CoreError::field(out, "path", "output path has no folder name"))?;
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(|e| CoreError::io(parent, e))?;
    Ok(parent.join(format!(".{}.{kind}", name.to_string_lossy())))
}

/// Removes temporary siblings `.NAME.tmp-PID` / `.NAME.old-PID` (of files or folders) left in
/// `parent` by processes that no longer run; returns what was removed.
pub fn clean_stale_temporaries(parent: &Path) -> Result<Vec<PathBuf>> {
    let entries = match std::fs::read_dir(parent) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(CoreError::io(parent, e)),
    };
    let mut removed = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| CoreError::io(parent, e))?;
        let name = entry.file_name().to_string_lossy().to_string();
        let Some(pid) = temporary_pid(&name) else {
            continue;
        };
        if pid_alive(pid) {
            continue;
        }
        let path = entry.path();
        let result = match path.is_dir() {
            true => std::fs::remove_dir_all(&path),
            false => std::fs::remove_file(&path),
        };
        result.map_err(|e| CoreError::io(&path, e))?;
        removed.push(path);
    }
    removed.sort();
    Ok(removed)
}

/// The PID of a temporary name `.NAME.tmp-PID` or `.NAME.old-PID`.
fn temporary_pid(name: &str) -> Option<u32> {
    if !name.starts_with('.') {
        return None;
    }
    let (head, pid) = name.rsplit_once('-')?;
    (head.ends_with(".tmp") || head.ends_with(".old"))
        .then(|| pid.parse().ok())
        .flatten()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_live_lock_refuses_a_second_writer_and_a_dead_one_is_taken_over() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("ds");
        let lock = OutputLock::acquire(&out).unwrap();
        let err = OutputLock::acquire(&out).unwrap_err().to_string();
        assert!(
            err.contains(&std::process::id().to_string()),
            "error names the PID: {err}"
        );
        drop(lock);
        std::fs::write(tmp.path().join(".ds.lock"), "4000000000").unwrap();
        let lock = OutputLock::acquire(&out).unwrap();
        assert_eq!(
            std::fs::read_to_string(lock.path()).unwrap(),
            std::process::id().to_string()
        );
    }

    #[test]
    fn only_a_marked_folder_of_the_same_kind_that_is_no_input_is_replaceable() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("out");
        check_replaceable(&out, OutputKind::Run, &[]).unwrap();
        std::fs::create_dir(&out).unwrap();
        std::fs::write(out.join("notes.txt"), "mine").unwrap();
        let err = check_replaceable(&out, OutputKind::Run, &[]).unwrap_err();
        assert!(err.to_string().contains(MARKER_FILE), "{err}");
        OutputKind::Dataset.mark(&out).unwrap();
        let err = check_replaceable(&out, OutputKind::Run, &[]).unwrap_err();
        assert!(err.to_string().contains("holds a dataset"), "{err}");
        check_replaceable(&out, OutputKind::Dataset, &[]).unwrap();
        let err = check_replaceable(&out, OutputKind::Dataset, &[&out]).unwrap_err();
        assert!(matches!(err, CoreError::OutputIsInput { .. }), "{err}");
        let inner = out.join("sub");
        let err = check_replaceable(&tmp.path().join("."), OutputKind::Dataset, &[&inner]);
        assert!(matches!(err, Err(CoreError::OutputIsInput { .. })));
    }

    #[test]
    fn stale_temporaries_of_dead_processes_are_removed_and_live_ones_kept() {
        let tmp = tempfile::tempdir().unwrap();
        let dead = tmp.path().join(".ds.tmp-4000000000");
        let live = tmp.path().join(format!(".ds.tmp-{}", std::process::id()));
        let other = tmp.path().join("ds.tmp-4000000000");
        for dir in [&dead, &live, &other] {
            std::fs::create_dir(dir).unwrap();
        }
        std::fs::write(tmp.path().join(".x.json.old-4000000001"), "").unwrap();
        let removed = clean_stale_temporaries(tmp.path()).unwrap();
        assert_eq!(removed.len(), 2, "{removed:?}");
        assert!(!dead.exists() && live.exists() && other.exists());
    }
}
