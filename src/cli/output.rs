//! Output folders that hold exactly one run's results, complete or not at all: a run writes
//! into a staging folder beside the target and renames it into place at the end. A folder that
//! homing wrote before (it carries [`MARKER`]) is replaced whole; any other non-empty folder is
//! the user's and is refused.

use std::path::{Component, Path, PathBuf};

use super::Failure;

/// The file that marks a folder as one run's outputs written by homing.
pub(crate) const MARKER: &str = ".homing-run";

/// An output folder being written: everything goes to [`Staging::path`], and
/// [`Staging::commit`] puts it in place. Dropped without a commit, the staging folder is removed.
pub(crate) struct Staging {
    target: PathBuf,
    parent: PathBuf,
    name: String,
    staging: PathBuf,
    committed: bool,
}

impl Staging {
    /// Staging for `target`, checked first: it must be absent, empty, or an earlier run's.
    pub(crate) fn new(target: PathBuf) -> Result<Staging, Failure> {
        if target.exists() {
            if !target.is_dir() {
                return Err(Failure::BadInput(format!(
                    "--out '{}' exists and is not a folder",
                    target.display()
                )));
            }
            let empty = std::fs::read_dir(&target)
                .map_err(|e| {
                    Failure::Other(anyhow::anyhow!("cannot read '{}': {e}", target.display()))
                })?
                .next()
                .is_none();
            if !empty && !target.join(MARKER).exists() {
                return Err(Failure::BadInput(format!(
                    "--out '{}' holds files that homing did not write: choose another folder (nothing of yours is overwritten)",
                    target.display()
                )));
            }
        }
        let parent = match target.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        std::fs::create_dir_all(&parent).map_err(|e| {
            Failure::Other(anyhow::anyhow!("cannot create '{}': {e}", parent.display()))
        })?;
        let name = target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "out".into());
        remove_abandoned(&parent, &name);
        let staging = parent.join(format!(".{name}.partial-{}", std::process::id()));
        if staging.exists() {
            let _ = std::fs::remove_dir_all(&staging);
        }
        std::fs::create_dir_all(&staging).map_err(|e| {
            Failure::Other(anyhow::anyhow!(
                "cannot create '{}': {e}",
                staging.display()
            ))
        })?;
        Ok(Staging {
            target,
            parent,
            name,
            staging,
            committed: false,
        })
    }

    /// Where the run writes.
    pub(crate) fn path(&self) -> &Path {
        &self.staging
    }

    /// Puts the results in place: an earlier run's folder is replaced whole.
    pub(crate) fn commit(mut self) -> Result<PathBuf, Failure> {
        let io = |what: &str, p: &Path, e: std::io::Error| {
            Failure::Other(anyhow::anyhow!("cannot {what} '{}': {e}", p.display()))
        };
        std::fs::write(
            self.staging.join(MARKER),
            "one run's outputs, written by homing\n",
        )
        .map_err(|e| io("write", &self.staging, e))?;
        if self.target.exists() {
            let old = self
                .parent
                .join(format!(".{}.old-{}", self.name, std::process::id()));
            std::fs::rename(&self.target, &old).map_err(|e| io("move aside", &self.target, e))?;
            std::fs::rename(&self.staging, &self.target)
                .map_err(|e| io("rename into place", &self.staging, e))?;
            let _ = std::fs::remove_dir_all(&old);
        } else {
            std::fs::rename(&self.staging, &self.target)
                .map_err(|e| io("rename into place", &self.staging, e))?;
        }
        self.committed = true;
        Ok(self.target.clone())
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}

/// Removes the staging folders of earlier runs into `parent/name` whose process is gone (a run
/// killed outright cannot remove its own).
fn remove_abandoned(parent: &Path, name: &str) {
    let prefixes = [format!(".{name}.partial-"), format!(".{name}.old-")];
    let Ok(entries) = std::fs::read_dir(parent) else {
        return;
    };
    for e in entries.flatten() {
        let file = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = prefixes.iter().find_map(|p| file.strip_prefix(p.as_str())) else {
            continue;
        };
        let alive = pid
            .parse::<u32>()
            .is_ok_and(|p| Path::new(&format!("/proc/{p}")).exists());
        if !alive {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

/// A scenario name as one component of a path under `out/`: letters, digits, `-`, `_` and `.`
/// kept, anything else (separators, `..`, a leading `/`) replaced by `_`.
pub(crate) fn folder_name(name: &str) -> String {
    let mut s: String = name
        .chars()
        .map(|c| {
            if c.is_alphanumeric() || matches!(c, '-' | '_' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty()
        || Path::new(&s)
            .components()
            .any(|c| !matches!(c, Component::Normal(_)))
        || s.starts_with('.')
    {
        s = format!("_{s}");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_stay_one_folder_under_out() {
        for (name, want) in [
            ("thesis-i", "thesis-i"),
            ("../../x", "_.._.._x"),
            ("/tmp/x", "_tmp_x"),
            ("..", "_.."),
            ("", "_"),
        ] {
            let f = folder_name(name);
            assert_eq!(f, want);
            let p = Path::new("out").join(&f);
            assert_eq!(
                p.parent(),
                Some(Path::new("out")),
                "{name} -> {}",
                p.display()
            );
        }
    }

    #[test]
    fn a_run_replaces_an_earlier_run_whole_and_refuses_a_users_folder() {
        let root = std::env::temp_dir().join(format!("homing-staging-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let target = root.join("run");
        let s = Staging::new(target.clone()).ok().unwrap();
        std::fs::write(s.path().join("a.txt"), "first").unwrap();
        std::fs::write(s.path().join("only-first.txt"), "x").unwrap();
        s.commit().ok().unwrap();
        let s = Staging::new(target.clone()).ok().unwrap();
        std::fs::write(s.path().join("a.txt"), "second").unwrap();
        // Before the commit the earlier results are whole.
        assert_eq!(
            std::fs::read_to_string(target.join("a.txt")).unwrap(),
            "first"
        );
        s.commit().ok().unwrap();
        assert_eq!(
            std::fs::read_to_string(target.join("a.txt")).unwrap(),
            "second"
        );
        assert!(!target.join("only-first.txt").exists());
        // An abandoned run leaves nothing.
        let s = Staging::new(target.clone()).ok().unwrap();
        let staging = s.path().to_path_buf();
        drop(s);
        assert!(!staging.exists());
        // A run killed outright leaves its staging folder; the next run into the same place
        // removes it (its process is gone).
        let abandoned = root.join(".run.partial-4000000000");
        std::fs::create_dir_all(&abandoned).unwrap();
        drop(Staging::new(target.clone()).ok().unwrap());
        assert!(!abandoned.exists());
        // A folder of the user's.
        let mine = root.join("mine");
        std::fs::create_dir_all(&mine).unwrap();
        std::fs::write(mine.join("notes.txt"), "keep").unwrap();
        assert!(matches!(
            Staging::new(mine.clone()),
            Err(Failure::BadInput(_))
        ));
        assert_eq!(
            std::fs::read_to_string(mine.join("notes.txt")).unwrap(),
            "keep"
        );
        let _ = std::fs::remove_dir_all(&root);
    }
}
