//! What a command runs with: the configuration file (paths in it resolved beside it) and
//! the robot description it names, checked against each other before anything moves.

use std::path::PathBuf;

use anyhow::{Context, Result};
use quartet_model::Description;
use quartet_runtime::config::DaemonConfig;

pub(crate) fn load_config(path: Option<&PathBuf>) -> Result<(DaemonConfig, String)> {
    match path {
        None => Ok((DaemonConfig::default(), String::new())),
        Some(p) => {
            let text = quartet_model::description::read_text(p.as_ref(), "configuration")?;
            let mut cfg = DaemonConfig::parse(&text).with_context(|| p.display().to_string())?;
            // `robot = "robot.toml"` (and `trajectory = …`) is the file beside the
            // configuration, wherever quartet was started.
            if let Some(dir) = p.parent() {
                let files = [&mut cfg.robot, &mut cfg.trajectory, &mut cfg.drives.eds];
                for file in files.into_iter().flatten() {
                    if std::path::Path::new(file.as_str()).is_relative() {
                        *file = dir.join(&*file).display().to_string();
                    }
                }
            }
            Ok((cfg, text))
        }
    }
}

/// How messages name a configuration: its file, or the defaults.
pub(crate) fn config_name(path: Option<&PathBuf>) -> String {
    path.map_or("the default configuration".into(), |p| {
        p.display().to_string()
    })
}

/// The robot description in `path` (`None`: the built-in robot), and its text.
pub(crate) fn robot_file(path: Option<&std::path::Path>) -> Result<(Description, String)> {
    match path {
        None => Ok((
            Description::default_robot(),
            quartet_model::description::DEFAULT_TOML.to_string(),
        )),
        Some(p) => {
            let text = quartet_model::description::read_text(p, "robot description")?;
            let desc = Description::parse(&text).with_context(|| p.display().to_string())?;
            Ok((desc, text))
        }
    }
}

/// The robot of `cfg`, checked to fit the wire's ranges.
pub(crate) fn load_robot(cfg: &DaemonConfig) -> Result<(Description, String)> {
    let (desc, text) = robot_file(cfg.robot.as_deref().map(std::path::Path::new))?;
    if let Some(p) = &cfg.robot {
        quartet_runtime::config::check_robot_fits_wire(&desc).with_context(|| p.clone())?;
    }
    Ok((desc, text))
}

/// The robot of `cfg` (the configuration file `cfg_name`, for the messages), and the
/// configuration's gains checked against it: what keeps the loop stable on that robot,
/// before anything reaches the drives (`run`, `demo`, `check-config`).
pub(crate) fn load_robot_for_drives(
    cfg: &DaemonConfig,
    cfg_name: &str,
) -> Result<(Description, String)> {
    let (desc, text) = load_robot(cfg)?;
    cfg.validate_for(&desc)
        .with_context(|| cfg_name.to_string())?;
    if let Some(path) = &cfg.drives.eds {
        check_drive_eds(path.as_ref()).with_context(|| cfg_name.to_string())?;
    }
    Ok((desc, text))
}

/// `drives.eds`: the drives' data sheet read (a regular file, bounded) and checked for every
/// object the CiA 402 start-up uses; every shortfall named in one line.
fn check_drive_eds(path: &std::path::Path) -> Result<()> {
    use quartet_canopen::eds;
    let at = || format!("drives.eds = {}", path.display());
    let text =
        quartet_files::read_text(path, eds::MAX_LEN as u64, "drives' EDS").with_context(at)?;
    let eds = eds::parse(&text).with_context(at)?;
    let short = quartet_canopen::master::eds_shortfalls(&eds);
    if !short.is_empty() {
        anyhow::bail!(
            "{}: not a drive the CiA 402 start-up can configure: {}",
            at(),
            short.join("; ")
        );
    }
    Ok(())
}
