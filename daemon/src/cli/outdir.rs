//! The output folder of `quartet analyze`: what a run writes there is listed in a manifest
//! with each file's SHA-1, so that the next run into the same folder removes exactly that
//! before it writes (no stale figure of an earlier run survives beside the new report) and
//! never a file of anyone else: a listed file is removed only if it is a regular file (not
//! a link), of a kind analyze writes, and still holds the bytes analyze wrote. Every file is
//! written by atomic replacement, so a link planted at a report's name is replaced, its
//! target never written.

use std::io::Write;
use std::path::{Component, Path, PathBuf};

use anyhow::{bail, Context, Result};
use sha1::{Digest, Sha1};

/// The manifest: one line per file, `<sha1 hex>  <path relative to the folder>`.
pub const MANIFEST: &str = ".quartet-analysis";

/// The largest manifest read (bytes): a few hundred lines.
const MAX_MANIFEST: u64 = 1 << 20;

/// What analyze writes: only files with these endings are ever removed.
const OURS: [&str; 5] = [".md", ".html", ".json", ".png", ".svg"];

/// An output folder being written.
pub struct OutDir {
    dir: PathBuf,
    manifest: std::fs::File,
}

/// The hex SHA-1 of `bytes`.
fn sha1_hex(bytes: &[u8]) -> String {
    Sha1::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

impl OutDir {
    /// Creates `dir`, or empties it of what an earlier analysis listed in its manifest. A
    /// folder holding files without a manifest is refused: they are not ours to remove, and
    /// beside them the new report could not be told from what was there.
    pub fn prepare(dir: &Path) -> Result<Self> {
        let show = dir.display();
        match std::fs::symlink_metadata(dir) {
            Ok(m) if m.file_type().is_symlink() => {
                bail!("--out {show} is a symbolic link: give the folder itself")
            }
            Ok(m) if !m.is_dir() => bail!("--out {show} exists and is not a folder"),
            Ok(_) => {
                let manifest = dir.join(MANIFEST);
                if quartet_files::kind_at(&manifest).is_some() {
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
        let manifest = quartet_files::create_new(&dir.join(MANIFEST), "manifest")?;
        Ok(OutDir {
            dir: dir.to_path_buf(),
            manifest,
        })
    }

    /// Lists `file` (inside the folder), written with `bytes`, in the manifest.
    fn claim(&mut self, file: &Path, bytes: &[u8]) -> Result<()> {
        let rel = file.strip_prefix(&self.dir).unwrap_or(file);
        writeln!(self.manifest, "{}  {}", sha1_hex(bytes), rel.display())
            .and_then(|_| self.manifest.flush())
            .with_context(|| format!("cannot write {}", self.dir.join(MANIFEST).display()))
    }

    /// Lists files already written (figures, which their drawing code names and writes), and
    /// hands them back.
    pub fn claim_all(&mut self, files: Vec<PathBuf>) -> Result<Vec<PathBuf>> {
        for f in &files {
            let bytes = quartet_files::read_bytes(f, 256 << 20, "figure")?;
            self.claim(f, &bytes)?;
        }
        Ok(files)
    }

    /// Writes `text` to `name` in the folder (replacing it atomically, a link at its name
    /// replaced rather than followed).
    pub fn write(&mut self, name: &str, text: &str) -> Result<()> {
        let p = self.dir.join(name);
        quartet_files::replace(&p, text.as_bytes(), "report")?;
        self.claim(&p, text.as_bytes())
    }
}

/// Removes the files the manifest lists that are still ours (a path inside the folder, a
/// regular file of a kind analyze writes, the bytes it wrote), the sub-folders that leaves
/// empty, and the manifest. Anything else listed stays where it is.
fn remove_listed(dir: &Path, manifest: &Path) -> Result<()> {
    let text = quartet_files::read_text(manifest, MAX_MANIFEST, "manifest")?;
    let mut parents = Vec::new();
    for line in text.lines().filter(|l| !l.is_empty()) {
        // Manifests before the hashes list bare paths: nothing of those is known to be ours.
        let Some((hash, rel)) = line.split_once("  ") else {
            continue;
        };
        let rel = Path::new(rel);
        if !rel.components().all(|c| matches!(c, Component::Normal(_))) {
            bail!(
                "{}: \"{}\" is not a path inside the folder; remove the folder by hand",
                manifest.display(),
                rel.display()
            );
        }
        let name = rel.to_string_lossy();
        if !OURS.iter().any(|ext| name.ends_with(ext)) {
            continue;
        }
        let p = dir.join(rel);
        let ours = quartet_files::kind_at(&p) == Some(quartet_files::Kind::Regular)
            && quartet_files::read_bytes(&p, 256 << 20, "figure")
                .is_ok_and(|bytes| sha1_hex(&bytes) == hash);
        if ours {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_planted_manifest_and_a_planted_link_touch_nothing_of_anyone_else() {
        let d = std::env::temp_dir().join(format!("quartet-outdir-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        // Someone else's files beside the folder and in it, and a manifest naming them.
        let thesis = d.join("thesis.tex");
        std::fs::write(&thesis, "years of work").unwrap();
        let elsewhere =
            std::env::temp_dir().join(format!("quartet-outdir-{}-target", std::process::id()));
        std::fs::write(&elsewhere, "not a report").unwrap();
        std::os::unix::fs::symlink(&elsewhere, d.join("report.md")).unwrap();
        let hash_of_thesis = sha1_hex(b"years of work");
        std::fs::write(
            d.join(MANIFEST),
            format!("{hash_of_thesis}  thesis.tex\n0000  report.md\nfigures/old.png\n"),
        )
        .unwrap();
        let mut out = OutDir::prepare(&d).unwrap();
        assert_eq!(std::fs::read_to_string(&thesis).unwrap(), "years of work");
        out.write("report.md", "# the report\n").unwrap();
        assert_eq!(std::fs::read_to_string(&elsewhere).unwrap(), "not a report");
        assert_eq!(
            std::fs::read_to_string(d.join("report.md")).unwrap(),
            "# the report\n"
        );
        assert_eq!(
            quartet_files::kind_at(&d.join("report.md")),
            Some(quartet_files::Kind::Regular)
        );
        out.write("metrics.json", "{}\n").unwrap();
        drop(out);
        // The next analysis removes what this one wrote, and only that.
        std::fs::write(d.join("metrics.json.keep"), "mine").unwrap();
        std::fs::write(d.join("metrics.json"), "{\"edited\": true}\n").unwrap();
        let _out = OutDir::prepare(&d).unwrap();
        assert!(!d.join("report.md").exists(), "what it wrote is removed");
        assert!(
            d.join("metrics.json").exists(),
            "a file changed since is no longer known to be ours"
        );
        assert!(thesis.exists() && d.join("metrics.json.keep").exists());
        let _ = std::fs::remove_dir_all(&d);
        let _ = std::fs::remove_file(elsewhere);
    }
}
