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
///
/// On Unix the claim is an advisory `flock` on `.NAME.lock`, so the operating system releases
/// it when the holder exits, however it exits (a killed writer never blocks the next one, and a
/// recycled PID in a leftover lock file does not matter). The file holds the holder's PID for
/// the error message of a second writer. Elsewhere the file itself is the claim, and one left
/// by a killed writer must be removed by hand.
#[derive(Debug)]
pub struct OutputLock {
    path: PathBuf,
    /// The open, locked lock file; closing it releases the lock.
    _file: std::fs::File,
}

impl OutputLock {
    /// Claims `out` through the lock file `.NAME.lock` beside it. A claim held by a running
    /// writer (another process, or another thread of this one) is an error naming its PID.
    pub fn acquire(out: &Path) -> Result<OutputLock> {
        let path = sibling(out, "lock")?;
        for _ in 0..100 {
            let file = open_lock_file(&path)?;
            match try_lock(&file).map_err(|e| CoreError::io(&path, e))? {
                true if same_file(&file, &path) => {
                    write_pid(&file).map_err(|e| CoreError::io(&path, e))?;
                    return Ok(OutputLock { path, _file: file });
                }
                // The holder removed the file between our open and our lock: open the new one.
                true => continue,
                false => {
                    if let Some(pid) = lock_holder(&path) {
                        return Err(CoreError::BeingWritten {
                            path: out.into(),
                            pid,
                        });
                    }
                    // Taken an instant ago (no PID written yet) or being released: look again.
                    std::thread::sleep(std::time::Duration::from_millis(10));
                }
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
        // Removed while still locked, then unlocked when the file closes: a writer that opened
        // the old file meanwhile sees that it is no longer at the path and opens the new one.
        // Best effort: a file left behind is unlocked, and the next writer takes it.
        let _ = std::fs::remove_file(&self.path);
    }
}

fn open_lock_file(path: &Path) -> Result<std::fs::File> {
    std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .map_err(|e| CoreError::io(path, e))
}

/// Takes an exclusive lock without waiting; `false` when someone else holds it.
#[cfg(unix)]
fn try_lock(file: &std::fs::File) -> std::io::Result<bool> {
    use std::os::unix::io::AsRawFd;
    // SAFETY: `flock` on a file descriptor this function borrows for the whole call.
    let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if rc == 0 {
        return Ok(true);
    }
    let err = std::io::Error::last_os_error();
    match err.raw_os_error() {
        Some(libc::EWOULDBLOCK) => Ok(false),
        _ => Err(err),
    }
}

/// Without `flock`, an empty lock file counts as free and one holding a PID as taken.
#[cfg(not(unix))]
fn try_lock(file: &std::fs::File) -> std::io::Result<bool> {
    Ok(file.metadata()?.len() == 0)
}

/// Whether the open `file` is still the one at `path` (the holder may have removed it).
#[cfg(unix)]
fn same_file(file: &std::fs::File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (file.metadata(), std::fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

#[cfg(not(unix))]
fn same_file(_file: &std::fs::File, path: &Path) -> bool {
    path.exists()
}

fn write_pid(mut file: &std::fs::File) -> std::io::Result<()> {
    file.set_len(0)?;
    write!(file, "{}", std::process::id())?;
    file.flush()
}

fn lock_holder(path: &Path) -> Option<u32> {
    std::fs::read_to_string(path).ok()?.trim().parse().ok()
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

/// Moves the finished folder `tmp` (a sibling of `root`) to `root`; an existing `root` is
/// moved aside first and removed only once the new one is in place (and moved back if that
/// fails). Call it while holding `root`'s [`OutputLock`].
pub fn replace_folder(tmp: &Path, root: &Path) -> Result<()> {
    if std::fs::symlink_metadata(root).is_err() {
        return std::fs::rename(tmp, root).map_err(|e| CoreError::io(root, e));
    }
    let old = sibling(root, &format!("old-{}", std::process::id()))?;
    std::fs::rename(root, &old).map_err(|e| CoreError::io(root, e))?;
    if let Err(e) = std::fs::rename(tmp, root) {
        let _ = std::fs::rename(&old, root);
        let _ = std::fs::remove_dir_all(tmp);
        return Err(CoreError::io(root, e));
    }
    std::fs::remove_dir_all(&old).map_err(|e| CoreError::io(&old, e))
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
/// `parent` by processes that no longer run; returns what was removed. An `.NAME.old-PID`
/// whose `NAME` is missing is kept: its writer was killed between moving the old `NAME` aside
/// and moving the new one in, so it is the only copy of `NAME` ([`clean_stale_siblings`]
/// reports it).
pub fn clean_stale_temporaries(parent: &Path) -> Result<Vec<PathBuf>> {
    let mut removed = Vec::new();
    for temp in temporaries(parent)? {
        if pid_alive(temp.pid) || temp.is_only_copy(parent) {
            continue;
        }
        temp.remove()?;
        removed.push(temp.path);
    }
    removed.sort();
    Ok(removed)
}

/// Removes the temporary siblings of `out` (`.NAME.tmp-PID`, `.NAME.old-PID`) left by writers
/// that no longer run, or by an earlier process with this one's PID; call it while holding
/// `out`'s [`OutputLock`]. Fails, removing nothing, when an `.NAME.old-PID` is the only copy of
/// a missing `out` ([`check_no_orphan`]).
pub fn clean_stale_siblings(out: &Path) -> Result<Vec<PathBuf>> {
    let mut stale = stale_siblings(out)?;
    stale.sort_by(|a, b| a.path.cmp(&b.path));
    for temp in &stale {
        temp.remove()?;
    }
    Ok(stale.into_iter().map(|t| t.path).collect())
}

/// Fails when `out` is missing and a dead writer's `.NAME.old-PID` holds its previous contents,
/// so nothing is written over the way to get it back. Changes nothing.
pub fn check_no_orphan(out: &Path) -> Result<()> {
    stale_siblings(out).map(|_| ())
}

/// The temporary siblings of `out` whose writers no longer run (or had this one's PID); an
/// error when one of them is the only copy of a missing `out`.
fn stale_siblings(out: &Path) -> Result<Vec<Temporary>> {
    let name = out
        .file_name()
        .ok_or_else(|| CoreError::field(out, "path", "output path has no folder name"))?
        .to_string_lossy()
        .to_string();
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let stale: Vec<Temporary> = temporaries(parent)?
        .into_iter()
        .filter(|t| t.base == name && (t.pid == std::process::id() || !pid_alive(t.pid)))
        .collect();
    match stale.iter().find(|t| t.is_only_copy(parent)) {
        Some(only_copy) => Err(CoreError::Orphaned {
            path: out.into(),
            old: only_copy.path.clone(),
        }),
        None => Ok(stale),
    }
}

/// A temporary sibling: `.BASE.tmp-PID` (a write in progress) or `.BASE.old-PID` (the previous
/// `BASE`, moved aside while it is replaced).
#[derive(Debug)]
struct Temporary {
    path: PathBuf,
    base: String,
    old: bool,
    pid: u32,
}

impl Temporary {
    /// Parses a file name `.BASE.tmp-PID` or `.BASE.old-PID`.
    fn parse(parent: &Path, name: &str) -> Option<Temporary> {
        let (head, pid) = name.strip_prefix('.')?.rsplit_once('-')?;
        let pid = pid.parse().ok()?;
        let (base, old) = match (head.strip_suffix(".tmp"), head.strip_suffix(".old")) {
            (Some(base), _) => (base, false),
            (None, Some(base)) => (base, true),
            (None, None) => return None,
        };
        Some(Temporary {
            path: parent.join(name),
            base: base.to_string(),
            old,
            pid,
        })
    }

    /// Whether this is the previous contents of a `BASE` that no longer exists.
    fn is_only_copy(&self, parent: &Path) -> bool {
        self.old && std::fs::symlink_metadata(parent.join(&self.base)).is_err()
    }

    fn remove(&self) -> Result<()> {
        let result = match self.path.is_dir() {
            true => std::fs::remove_dir_all(&self.path),
            false => std::fs::remove_file(&self.path),
        };
        result.map_err(|e| CoreError::io(&self.path, e))
    }
}

/// The temporary siblings in `parent` (none when `parent` does not exist).
fn temporaries(parent: &Path) -> Result<Vec<Temporary>> {
    let entries = match std::fs::read_dir(parent) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(CoreError::io(parent, e)),
    };
    let mut out = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| CoreError::io(parent, e))?;
        if let Some(temp) = Temporary::parse(parent, &entry.file_name().to_string_lossy()) {
            out.push(temp);
        }
    }
    Ok(out)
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
        std::fs::write(tmp.path().join("x.json"), "new").unwrap();
        std::fs::write(tmp.path().join(".x.json.old-4000000001"), "").unwrap();
        let only_copy = tmp.path().join(".y.json.old-4000000001");
        std::fs::write(&only_copy, "the only copy of y.json").unwrap();
        let removed = clean_stale_temporaries(tmp.path()).unwrap();
        assert_eq!(removed.len(), 2, "{removed:?}");
        assert!(!dead.exists() && live.exists() && other.exists());
        assert!(
            only_copy.exists(),
            "the only copy of a missing output is kept"
        );
    }

    #[test]
    fn a_lock_left_by_a_killed_writer_is_free_and_a_held_one_is_not() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("ds");
        // A killed writer leaves its file behind, unlocked, maybe naming a PID now reused.
        std::fs::write(tmp.path().join(".ds.lock"), "1").unwrap();
        let lock = OutputLock::acquire(&out).unwrap();
        let thread_err = std::thread::scope(|s| s.spawn(|| OutputLock::acquire(&out)).join())
            .unwrap()
            .unwrap_err();
        assert!(
            matches!(thread_err, CoreError::BeingWritten { pid, .. } if pid == std::process::id()),
            "{thread_err}"
        );
        drop(lock);
        assert!(!tmp.path().join(".ds.lock").exists(), "lock file removed");
        drop(OutputLock::acquire(&out).unwrap());
    }

    #[test]
    fn stale_siblings_of_one_output_are_removed_under_its_lock() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("ds");
        let own = tmp.path().join(format!(".ds.tmp-{}", std::process::id()));
        let dead = tmp.path().join(".ds.tmp-4000000000");
        let neighbour = tmp.path().join(".dsx.tmp-4000000000");
        let old = tmp.path().join(".ds.old-4000000000");
        for dir in [&own, &dead, &neighbour, &old] {
            std::fs::create_dir(dir).unwrap();
        }
        let _lock = OutputLock::acquire(&out).unwrap();
        let err = clean_stale_siblings(&out).unwrap_err();
        assert!(matches!(err, CoreError::Orphaned { .. }), "{err}");
        assert!(err.to_string().contains("move it back"), "{err}");
        assert!(old.exists(), "the only copy of a missing output is kept");
        std::fs::create_dir(&out).unwrap();
        let removed = clean_stale_siblings(&out).unwrap();
        assert_eq!(removed.len(), 3, "{removed:?}");
        assert!(!own.exists() && !dead.exists() && !old.exists() && neighbour.exists());
    }
}
