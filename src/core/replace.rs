//! Replacing a folder by a staged one, atomically (a kill at any moment leaves the old or the new
//! folder at its place) and recoverably (what a killed replacement left is put back or removed by
//! [`recover`]), touching only folders that a replacement made and marked as its own.
//!
//! For a folder `dir` named `<name>`:
//! 1. [`Staging::new`] creates the hidden folder `.<name>.bedpose-stage-<pid>-<random>` beside
//!    `dir` and writes in it the token [`TOKEN_FILE`] (JSON: the target's name, the staging
//!    folder's own name, the name the old `dir` will be moved to,
//!    `.<name>.bedpose-old-<pid>-<random>`, and the writer's [`Identity`]), fsynced. The caller
//!    fills the folder.
//! 2. [`Staging::replace`] renames `dir`, when present, to the old name. It must be a folder of
//!    the caller's [`FolderKind`], or a symbolic link (which is only ever unlinked, never
//!    followed); anything else is refused.
//! 3. The staging folder is renamed to `dir` (the token moves with it).
//! 4. The old folder is removed, if it still is of the kind.
//! 5. The token is removed.
//!
//! [`recover`], called before a folder is read or replaced:
//! - `dir` holds a token that names it: a replacement got past step 3. The old folder the token
//!   names is removed (if of the kind; one that is not is left alone), then the token.
//! - each staging folder beside `dir` whose token parses, names `dir` and names that very folder,
//!   and whose writer has ended ([`process::check`]): when `dir` is missing (a kill between steps
//!   2 and 3), the old folder the token names is renamed back to `dir`; then the staging folder
//!   is removed. A writer that may still be running is waited for a moment when `dir` is missing,
//!   and is otherwise left alone.
//!
//! Nothing is matched by its name alone: a folder without a valid token is never touched, nor is
//! a folder that a valid token does not name (a user's `ds.old-1` or `.ds.bedpose-stage-x`).

use super::process::{self, Identity};
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The token a replacement writes in its staging folder; it moves to `dir` with the new content
/// and is removed once the old folder is gone.
pub const TOKEN_FILE: &str = ".bedpose-replace.json";
/// The token's `format` field.
const TOKEN_FORMAT: &str = "bedpose-replace 1";
/// Upper bound on a token file (one short line of JSON).
const MAX_TOKEN_BYTES: u64 = 16 << 10;
/// How long [`recover`] waits for a running writer to put `dir` back in place.
pub const LIVE_WRITER_WAIT: Duration = Duration::from_secs(2);

/// The folders a replacement may move aside and remove: one that holds the file `marker`
/// (removed last, so that a folder whose removal was interrupted is still recognised), or an
/// empty one.
#[derive(Clone, Copy, Debug)]
pub struct FolderKind {
    /// A file that every folder of this kind holds (e.g. `manifest.toml`).
    pub marker: &'static str,
    /// What such a folder is, for messages (e.g. "dataset").
    pub what: &'static str,
}

impl FolderKind {
    /// Whether `path` is a folder (not a link to one) that holds the marker or nothing but a
    /// token.
    pub fn holds(&self, path: &Path) -> bool {
        if !std::fs::symlink_metadata(path).is_ok_and(|m| m.is_dir()) {
            return false;
        }
        if path.join(self.marker).is_file() {
            return true;
        }
        std::fs::read_dir(path)
            .is_ok_and(|mut rd| rd.all(|e| e.is_ok_and(|e| e.file_name() == TOKEN_FILE)))
    }
}

/// A replacement that failed: the path it could not rename, create or write, and why.
#[derive(Debug)]
pub struct ReplaceError {
    pub path: PathBuf,
    pub source: std::io::Error,
    /// True when `path` was refused because it is not a folder of the kind (nothing changed).
    pub refused: bool,
}

impl std::fmt::Display for ReplaceError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.source)
    }
}

impl std::error::Error for ReplaceError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        Some(&self.source)
    }
}

fn err(path: &Path, source: std::io::Error) -> ReplaceError {
    ReplaceError {
        path: path.to_path_buf(),
        source,
        refused: false,
    }
}

/// The points of [`Staging::replace`], after each of which a kill leaves the old or the new
/// folder at `dir`. Each is a kill point of `core::test_hooks` ([`Step::kill_point`]) and a
/// call of the caller's hook, whose simulated kill stops the replacement there.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Step {
    /// The staging folder is complete and synced; nothing was renamed yet.
    Staged,
    /// The old `dir` was renamed to the token's old name (`dir` is missing until the next step;
    /// [`recover`] puts the old folder back if the writer dies here). Only when `dir` existed.
    OldMoved,
    /// The staging folder was renamed to `dir`.
    NewInPlace,
    /// The old folder was removed (the token in `dir` not yet).
    OldRemoved,
}

impl Step {
    /// The kill point (`core::test_hooks`) at this step.
    pub fn kill_point(self) -> &'static str {
        match self {
            Step::Staged => "replace-staged",
            Step::OldMoved => "replace-old-moved",
            Step::NewInPlace => "replace-new-in-place",
            Step::OldRemoved => "replace-old-removed",
        }
    }
}

/// Reach `step`: its kill point, then the caller's hook.
fn reach(step: Step, hook: &mut dyn FnMut(Step) -> bool) -> bool {
    super::test_hooks::kill_point(step.kill_point());
    hook(step)
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Token {
    format: String,
    /// The file name of `dir`.
    target: String,
    /// The staging folder's own file name.
    staging: String,
    /// The file name the old `dir` is moved to.
    old: String,
    writer: Identity,
}

/// The staging folders of this process whose replacement is still under way (their names): a
/// token of this process that is not listed here was left by a replacement that stopped.
static ACTIVE: Mutex<BTreeSet<String>> = Mutex::new(BTreeSet::new());

fn active() -> std::sync::MutexGuard<'static, BTreeSet<String>> {
    ACTIVE.lock().unwrap_or_else(|p| p.into_inner())
}

fn parent_of(dir: &Path) -> &Path {
    dir.parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
}

fn is_missing(path: &Path) -> bool {
    matches!(std::fs::symlink_metadata(path), Err(e) if e.kind() == std::io::ErrorKind::NotFound)
}

/// A staging folder beside `dir`, to be filled and then put in place by [`Staging::replace`].
/// Dropped without replacing (an error while filling it), it is removed.
#[derive(Debug)]
pub struct Staging {
    dir: PathBuf,
    path: PathBuf,
    token: Token,
    kind: FolderKind,
    /// Set once the folder must outlive this value (it is `dir` now, or a simulated kill).
    keep: bool,
}

impl Staging {
    /// Create the staging folder for replacing `dir` (and `dir`'s parent if needed), with its
    /// token written and synced.
    pub fn new(dir: &Path, kind: FolderKind) -> Result<Self, ReplaceError> {
        let target = dir
            .file_name()
            .and_then(|n| n.to_str())
            .ok_or_else(|| {
                err(
                    dir,
                    std::io::Error::new(
                        std::io::ErrorKind::InvalidInput,
                        "the path must end in a folder name in UTF-8",
                    ),
                )
            })?
            .to_string();
        let parent = parent_of(dir);
        std::fs::create_dir_all(parent).map_err(|e| err(parent, e))?;
        let writer = Identity::current();
        let (path, staging) = loop {
            let tag = format!("{}-{:016x}", writer.pid, rand::random::<u64>());
            let staging = format!(".{target}.bedpose-stage-{tag}");
            let path = parent.join(&staging);
            match std::fs::create_dir(&path) {
                Ok(()) => break (path, staging),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(e) => return Err(err(&path, e)),
            }
        };
        let old = staging.replacen(".bedpose-stage-", ".bedpose-old-", 1);
        let token = Token {
            format: TOKEN_FORMAT.into(),
            target,
            staging: staging.clone(),
            old,
            writer,
        };
        active().insert(staging);
        let me = Self {
            dir: dir.to_path_buf(),
            path,
            token,
            kind,
            keep: false,
        };
        me.write_token()?;
        Ok(me)
    }

    fn write_token(&self) -> Result<(), ReplaceError> {
        use std::io::Write;
        let path = self.path.join(TOKEN_FILE);
        let mut text = serde_json::to_string(&self.token).map_err(|e| err(&path, e.into()))?;
        text.push('\n');
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(|e| err(&path, e))?;
        f.write_all(text.as_bytes()).map_err(|e| err(&path, e))?;
        f.sync_all().map_err(|e| err(&path, e))?;
        super::fs::sync_dir(&self.path);
        super::fs::sync_dir(parent_of(&self.dir));
        Ok(())
    }

    /// The staging folder, to fill.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Put the staging folder in place of `dir` (the steps of the module's documentation).
    /// `hook` is called at each [`Step`] and stops the replacement when it returns false (the
    /// tests' simulated kill: everything is left as a kill there would leave it). An error
    /// before the second rename leaves `dir` as it was; an old folder that cannot be removed is
    /// left for [`recover`], and is no error.
    pub fn replace(mut self, hook: &mut dyn FnMut(Step) -> bool) -> Result<(), ReplaceError> {
        let dir = self.dir.clone();
        let parent = parent_of(&dir).to_path_buf();
        super::fs::sync_dir(&self.path);
        if !reach(Step::Staged, hook) {
            self.keep = true;
            return Ok(());
        }
        let old = parent.join(&self.token.old);
        let moved = match std::fs::symlink_metadata(&dir) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => false,
            Err(e) => return Err(err(&dir, e)),
            Ok(meta) => {
                if !meta.file_type().is_symlink() && !self.kind.holds(&dir) {
                    let (marker, what) = (self.kind.marker, self.kind.what);
                    return Err(ReplaceError {
                        refused: true,
                        ..err(
                            &dir,
                            std::io::Error::other(format!(
                                "not a {what} folder (no {marker}) nor an empty one: not replaced"
                            )),
                        )
                    });
                }
                std::fs::rename(&dir, &old).map_err(|e| err(&dir, e))?;
                true
            }
        };
        if moved && !reach(Step::OldMoved, hook) {
            self.keep = true;
            return Ok(());
        }
        if let Err(e) = std::fs::rename(&self.path, &dir) {
            if moved {
                let _ = std::fs::rename(&old, &dir);
            }
            return Err(err(&dir, e));
        }
        self.keep = true;
        super::fs::sync_dir(&parent);
        if !reach(Step::NewInPlace, hook) {
            return Ok(());
        }
        let removed = !moved || remove_of_kind(&old, self.kind).is_ok();
        if !reach(Step::OldRemoved, hook) {
            return Ok(());
        }
        if removed {
            let _ = std::fs::remove_file(dir.join(TOKEN_FILE));
            super::fs::sync_dir(&dir);
        }
        Ok(())
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        active().remove(&self.token.staging);
        if !self.keep {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

/// Remove `path`, a folder of `kind` (its marker last) or a symbolic link (unlinked). Anything
/// else is refused; a path already gone is fine.
fn remove_of_kind(path: &Path, kind: FolderKind) -> std::io::Result<()> {
    let gone = |r: std::io::Result<()>| match r {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        r => r,
    };
    let meta = match std::fs::symlink_metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        r => r?,
    };
    if meta.file_type().is_symlink() {
        return gone(std::fs::remove_file(path));
    }
    if !kind.holds(path) {
        return Err(std::io::Error::other(format!(
            "not a {} folder (no {}): not removed",
            kind.what, kind.marker
        )));
    }
    for e in std::fs::read_dir(path)? {
        let e = e?;
        if e.file_name() == kind.marker {
            continue;
        }
        if e.file_type()?.is_dir() {
            gone(std::fs::remove_dir_all(e.path()))?;
        } else {
            gone(std::fs::remove_file(e.path()))?;
        }
    }
    gone(std::fs::remove_file(path.join(kind.marker)))?;
    gone(std::fs::remove_dir(path))
}

/// The token in `folder`, if it parses and is a token of a replacement of the folder named
/// `target` beside it (its old name one that such a replacement chooses).
fn read_token(folder: &Path, target: &str) -> Option<Token> {
    let text =
        super::fs::read_text_limited(&folder.join(TOKEN_FILE), MAX_TOKEN_BYTES, "MAX_TOKEN_BYTES")
            .ok()?;
    let t: Token = serde_json::from_str(text.trim()).ok()?;
    let one_name = |n: &str| !n.contains('/') && !n.contains('\0');
    (t.format == TOKEN_FORMAT
        && t.target == target
        && t.staging.starts_with(&format!(".{target}.bedpose-stage-"))
        && t.old.starts_with(&format!(".{target}.bedpose-old-"))
        && one_name(&t.staging)
        && one_name(&t.old))
    .then_some(t)
}

/// Whether the writer of `t` may still be at work: in this process, when its replacement is
/// under way; elsewhere, when its process may still be running.
fn writer_at_work(t: &Token) -> bool {
    if t.writer.pid == std::process::id() as i32 && process::may_be_running(&t.writer) {
        return active().contains(&t.staging);
    }
    process::may_be_running(&t.writer)
}

/// Finish or undo what interrupted replacements of `dir` left (the module's documentation):
/// only folders that a valid token names are touched. Best effort: nothing here fails.
pub fn recover(dir: &Path, kind: FolderKind) {
    recover_within(dir, kind, LIVE_WRITER_WAIT);
}

/// [`recover`], waiting at most `wait` for a running writer to put `dir` back.
fn recover_within(dir: &Path, kind: FolderKind, wait: Duration) {
    let Some(name) = dir.file_name().and_then(|n| n.to_str()) else {
        return;
    };
    let parent = parent_of(dir);
    finish(dir, name, kind);
    let prefix = format!(".{name}.bedpose-stage-");
    let Ok(rd) = std::fs::read_dir(parent) else {
        return;
    };
    let mut stagings: Vec<(PathBuf, Token)> = rd
        .flatten()
        .filter_map(|e| {
            let file_name = e.file_name().into_string().ok()?;
            if !file_name.starts_with(&prefix) {
                return None;
            }
            let path = e.path();
            if !std::fs::symlink_metadata(&path).ok()?.is_dir() {
                return None;
            }
            let token = read_token(&path, name)?;
            (token.staging == file_name).then_some((path, token))
        })
        .collect();
    stagings.sort_by(|a, b| a.0.cmp(&b.0));
    for (path, token) in stagings {
        if writer_at_work(&token) {
            let start = Instant::now();
            while is_missing(dir) && start.elapsed() < wait {
                std::thread::sleep(Duration::from_millis(20));
            }
            continue;
        }
        if is_missing(dir) {
            let old = parent.join(&token.old);
            let link = std::fs::symlink_metadata(&old).is_ok_and(|m| m.file_type().is_symlink());
            if link || kind.holds(&old) {
                let _ = std::fs::rename(&old, dir);
                super::fs::sync_dir(parent);
            }
        }
        let _ = std::fs::remove_dir_all(&path);
    }
}

/// A replacement that got past its second rename left its token in `dir`: remove the old folder
/// it names (if still of the kind), then the token.
fn finish(dir: &Path, name: &str, kind: FolderKind) {
    if !std::fs::symlink_metadata(dir).is_ok_and(|m| m.is_dir()) {
        return;
    }
    let Some(token) = read_token(dir, name) else {
        return;
    };
    let old = parent_of(dir).join(&token.old);
    let link = std::fs::symlink_metadata(&old).is_ok_and(|m| m.file_type().is_symlink());
    if (is_missing(&old) || link || kind.holds(&old)) && remove_of_kind(&old, kind).is_err() {
        // Kept, so that a later recovery tries again.
        return;
    }
    // Gone, or no longer of the kind (then not ours to remove).
    let _ = std::fs::remove_file(dir.join(TOKEN_FILE));
}

#[cfg(test)]
mod tests {
    use super::*;

    const KIND: FolderKind = FolderKind {
        marker: "marker.txt",
        what: "test",
    };

    fn names_in(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        v.sort();
        v
    }

    /// A folder of the kind holding `content` in `data.txt`.
    fn make(path: &Path, content: &str) {
        std::fs::create_dir_all(path).unwrap();
        std::fs::write(path.join("marker.txt"), "m").unwrap();
        std::fs::write(path.join("data.txt"), content).unwrap();
    }

    fn content(path: &Path) -> String {
        std::fs::read_to_string(path.join("data.txt")).unwrap()
    }

    /// Replace `dir` by a folder holding `text`, "killed" after `stop` (None: to the end).
    fn replace(dir: &Path, text: &str, stop: Option<Step>) {
        let s = Staging::new(dir, KIND).unwrap();
        make(s.path(), text);
        s.replace(&mut |step| Some(step) != stop).unwrap();
    }

    #[test]
    fn a_kill_after_any_step_leaves_the_old_or_the_new_folder() {
        for stop in [
            Step::Staged,
            Step::OldMoved,
            Step::NewInPlace,
            Step::OldRemoved,
        ] {
            let d = tempfile::tempdir().unwrap();
            let dir = d.path().join("ds");
            make(&dir, "old");
            replace(&dir, "new", Some(stop));
            recover(&dir, KIND);
            let want = match stop {
                Step::Staged | Step::OldMoved => "old",
                Step::NewInPlace | Step::OldRemoved => "new",
            };
            assert_eq!(content(&dir), want, "killed after {stop:?}");
            // Recovery removed everything the kill left, token included.
            assert_eq!(names_in(d.path()), ["ds"], "killed after {stop:?}");
            assert_eq!(names_in(&dir), ["data.txt", "marker.txt"], "{stop:?}");
            replace(&dir, "next", None);
            assert_eq!(content(&dir), "next");
            assert_eq!(names_in(d.path()), ["ds"]);
        }
    }

    #[test]
    fn a_first_replacement_killed_before_its_rename_leaves_nothing_after_recovery() {
        let d = tempfile::tempdir().unwrap();
        let dir = d.path().join("ds");
        replace(&dir, "new", Some(Step::Staged));
        assert_eq!(names_in(d.path()).len(), 1, "the staging folder");
        recover(&dir, KIND);
        assert!(names_in(d.path()).is_empty());
        // Dropped unfilled (an error while writing): removed at once.
        drop(Staging::new(&dir, KIND).unwrap());
        assert!(names_in(d.path()).is_empty());
    }

    #[test]
    fn recovery_touches_only_folders_that_a_valid_token_names() {
        let d = tempfile::tempdir().unwrap();
        let dir = d.path().join("ds");
        // Left by a replacement killed between its renames: `ds` missing.
        let s = Staging::new(&dir, KIND).unwrap();
        make(s.path(), "new");
        make(&dir, "old");
        let real = s.path().join(TOKEN_FILE);
        s.replace(&mut |step| step != Step::OldMoved).unwrap();
        assert!(is_missing(&dir));
        // The user's folders: named like ours, or holding a token that is not valid here.
        let user_old = d.path().join("ds.old-5");
        make(&user_old, "user old");
        let look_alike = d.path().join(".ds.bedpose-stage-1-0");
        make(&look_alike, "look-alike");
        std::fs::write(look_alike.join(TOKEN_FILE), "{not json").unwrap();
        let user_hidden_old = d.path().join(".ds.bedpose-old-1-0");
        make(&user_hidden_old, "hidden old");
        let mut other_target = None;
        for (i, edit) in ["target", "staging", "old", "format"]
            .into_iter()
            .enumerate()
        {
            // A copy of a real token with one field changed, in a folder named as that
            // field would say.
            let text = std::fs::read_to_string(&real).unwrap();
            let mut t: Token = serde_json::from_str(&text).unwrap();
            t.writer.pid = 1 << 30; // no such process: it would count as ended
            let folder = format!(".ds.bedpose-stage-9-{i}");
            t.staging = folder.clone();
            match edit {
                "target" => t.target = "other".into(),
                "staging" => t.staging = ".ds.bedpose-stage-elsewhere".into(),
                "old" => t.old = "ds.old-5".into(),
                _ => t.format = "bedpose-replace 0".into(),
            }
            let p = d.path().join(&folder);
            make(&p, edit);
            std::fs::write(p.join(TOKEN_FILE), serde_json::to_string(&t).unwrap()).unwrap();
            if edit == "target" {
                other_target = Some(p);
            }
        }
        let before = names_in(d.path());
        recover(&dir, KIND);
        assert_eq!(content(&dir), "old", "put back");
        let after = names_in(d.path());
        // Only the real staging folder and its old folder (now `ds` again) changed.
        let gone: Vec<&String> = before.iter().filter(|n| !after.contains(n)).collect();
        assert_eq!(gone.len(), 2, "{gone:?}");
        assert!(
            gone.iter().all(|n| n.starts_with(".ds.bedpose-")),
            "{gone:?}"
        );
        assert_eq!(content(&user_old), "user old");
        assert_eq!(content(&look_alike), "look-alike");
        assert_eq!(content(&user_hidden_old), "hidden old");
        assert_eq!(content(&other_target.unwrap()), "target");
        // A token in `ds` naming a folder that is not of the kind: that folder is left alone.
        let s = Staging::new(&dir, KIND).unwrap();
        make(s.path(), "new");
        let old_name = s.token.old.clone();
        s.replace(&mut |step| step != Step::NewInPlace).unwrap();
        let old = d.path().join(&old_name);
        std::fs::remove_file(old.join("marker.txt")).unwrap();
        recover(&dir, KIND);
        assert_eq!(content(&old), "old", "not of the kind: kept");
        assert!(!dir.join(TOKEN_FILE).exists());
    }

    #[test]
    fn a_running_writer_is_waited_for_then_left_alone() {
        let d = tempfile::tempdir().unwrap();
        let dir = d.path().join("ds");
        let s = Staging::new(&dir, KIND).unwrap();
        make(s.path(), "new");
        make(&dir, "old");
        let (staging, old_name) = (s.path().to_path_buf(), s.token.old.clone());
        s.replace(&mut |step| step != Step::OldMoved).unwrap();
        // Its writer, as if another process that is still running (pid 1, its start time).
        let mut t: Token =
            serde_json::from_str(&std::fs::read_to_string(staging.join(TOKEN_FILE)).unwrap())
                .unwrap();
        t.writer = Identity {
            pid: 1,
            boot_id: process::boot_id(),
            start_time: process::process_start_time(1),
        };
        std::fs::write(staging.join(TOKEN_FILE), serde_json::to_string(&t).unwrap()).unwrap();
        let before = names_in(d.path());
        let t0 = Instant::now();
        recover_within(&dir, KIND, Duration::from_millis(300));
        assert!(t0.elapsed() >= Duration::from_millis(300), "waited");
        assert_eq!(names_in(d.path()), before, "nothing touched");
        // The writer finishes its rename while a recovery waits: it stops waiting.
        let mover = {
            let (staging, dir) = (staging.clone(), dir.clone());
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(100));
                std::fs::rename(staging, dir).unwrap();
            })
        };
        let t0 = Instant::now();
        recover_within(&dir, KIND, Duration::from_secs(20));
        mover.join().unwrap();
        assert!(t0.elapsed() < Duration::from_secs(10));
        assert_eq!(content(&dir), "new");
        // Past the second rename, recovery finishes the replacement whoever its writer.
        recover(&dir, KIND);
        assert_eq!(names_in(d.path()), ["ds"]);
        assert!(!d.path().join(old_name).exists());
    }

    #[test]
    fn a_folder_not_of_the_kind_is_never_replaced() {
        let d = tempfile::tempdir().unwrap();
        let dir = d.path().join("ds");
        std::fs::create_dir(&dir).unwrap();
        std::fs::write(dir.join("mine.txt"), "mine").unwrap();
        let s = Staging::new(&dir, KIND).unwrap();
        make(s.path(), "new");
        let e = s.replace(&mut |_| true).unwrap_err();
        assert!(e.to_string().contains("not a test folder"), "{e}");
        assert_eq!(names_in(d.path()), ["ds"], "the staging folder removed");
        assert_eq!(names_in(&dir), ["mine.txt"]);
        // A symbolic link is replaced by unlinking it; its target is not touched.
        let target = d.path().join("target");
        make(&target, "linked");
        std::fs::remove_dir_all(&dir).unwrap();
        std::os::unix::fs::symlink(&target, &dir).unwrap();
        replace(&dir, "new", None);
        assert_eq!(content(&dir), "new");
        assert_eq!(content(&target), "linked");
        assert_eq!(names_in(d.path()), ["ds", "target"]);
    }
}
