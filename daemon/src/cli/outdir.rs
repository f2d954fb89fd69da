//! The output folder of `quartet analyze`: what a run writes there is listed in a manifest,
//! so that the next run into the same folder removes exactly that before it writes (no stale
//! figure of an earlier run survives beside the new report) and never a file of anyone else.

use std::io::Write;
use std::path::{Component, Path, PathBuf};

use anyhow::{bail, Context, Result};

/// The manifest: one path per line, relative to the folder.
pub const MANIFEST: &str = ".quartet-analysis";

/// An output folder being written.
pub struct OutDir {
    dir: PathBuf,
    manifest: std::fs::File,
}

impl OutDir {
    /// Creates `dir`, or empties it of what an earlier analysis listed in its manifest. A
    /// folder holding files without a manifest is refused: they are not ours to remove, and
    /// beside them the new report could not be told from what was there.
    pub fn prepare(dir: &Path) -> Result<Self> {
        let show = dir.display();
        match std::fs::metadata(dir) {
            Ok(m) if !m.is_dir() => bail!("--out {show} exists and is not a folder"),
            Ok(_) => {
                let manifest = dir.join(MANIFEST);
                if manifest.exists() {
                    remove_listed(dir, &manifest)?;
                } else if std::fs::read_dir(dir)
                    .with_context(|| format!("cannot read {show}"))?
                    .next()
                    .is_some()
                {
                    bail!(
                        "--out {show} holds files that no quartet analysis wrote (no {MANIFEST} in it): \
                         give an empty or new folder"
                    );
                }
            }
            Err(_) => {
                std::fs::create_dir_all(dir).with_context(|| format!("cannot create {show}"))?
            }
        }
        let manifest = std::fs::File::create(dir.join(MANIFEST))
            .with_context(|| format!("cannot write {}", dir.join(MANIFEST).display()))?;
        Ok(OutDir {
            dir: dir.to_path_buf(),
            manifest,
        })
    }

    /// Lists `file` (inside the folder) in the manifest: call it before writing the file,
    /// so that a run that dies half-way leaves nothing unlisted.
    pub fn claim(&mut self, file: &Path) -> Result<()> {
        let rel = file.strip_prefix(&self.dir).unwrap_or(file);
        writeln!(self.manifest, "{}", rel.display())
            .and_then(|_| self.manifest.flush())
            .with_context(|| format!("cannot write {}", self.dir.join(MANIFEST).display()))
    }

    /// Lists files already written (figures, which their drawing code names), and hands
    /// them back.
    pub fn claim_all(&mut self, files: Vec<PathBuf>) -> Result<Vec<PathBuf>> {
        for f in &files {
            self.claim(f)?;
        }
        Ok(files)
    }

    /// Writes `text` to `name` in the folder.
    pub fn write(&mut self, name: &str, text: &str) -> Result<()> {
        let p = self.dir.join(name);
        self.claim(&p)?;
        std::fs::write(&p, text).with_context(|| format!("cannot write {}", p.display()))
    }
}

/// Removes the regular files the manifest lists (paths inside the folder only), the
/// sub-folders that leaves empty, and the manifest.
fn remove_listed(dir: &Path, manifest: &Path) -> Result<()> {
    let text = std::fs::read_to_string(manifest)
        .with_context(|| format!("cannot read {}", manifest.display()))?;
    let mut parents = Vec::new();
    for line in text.lines().filter(|l| !l.is_empty()) {
        let rel = Path::new(line);
        if !rel.components().all(|c| matches!(c, Component::Normal(_))) {
            bail!(
                "{}: \"{line}\" is not a path inside the folder; remove the folder by hand",
                manifest.display()
            );
        }
        let p = dir.join(rel);
        if p.symlink_metadata().is_ok_and(|m| m.is_file()) {
            std::fs::remove_file(&p).with_context(|| format!("cannot remove {}", p.display()))?;
        }
        if let Some(parent) = rel.parent().filter(|p| !p.as_os_str().is_empty()) {
            parents.push(dir.join(parent));
        }
    }
    for p in parents {
        let _ = std::fs::remove_dir(p); // only succeeds when empty, as wanted
    }
    std::fs::remove_file(manifest).with_context(|| format!("cannot remove {}", manifest.display()))
}
