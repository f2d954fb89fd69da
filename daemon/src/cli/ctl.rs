//! `quartet ctl`: the operator socket's client. One request, one reply, within
//! [`TIMEOUT`]; exit 0 when the daemon accepted it, 1 when it refused (the reason printed),
//! 2 when there is no daemon to ask.

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use serde_json::{json, Value};

use quartet_model::trajectory::file::{self, Format};
use quartet_runtime::operator::MAX_LINE;

use super::load::load_config;

/// How long a request waits for its reply.
pub const TIMEOUT: Duration = Duration::from_secs(5);
/// How long a move waits: the daemon checks it first, for up to its check timeout.
pub const MOVE_TIMEOUT: Duration =
    Duration::from_secs(quartet_runtime::operator::checker::CHECK_TIMEOUT.as_secs() + 5);

/// `quartet ctl`.
#[derive(Args)]
pub struct CtlArgs {
    /// The daemon's operator socket [default: the configuration's operator.socket].
    #[arg(long)]
    socket: Option<PathBuf>,
    /// Configuration naming the socket.
    #[arg(long)]
    config: Option<PathBuf>,
    #[command(subcommand)]
    request: Request,
}

#[derive(Subcommand)]
enum Request {
    /// State, times, tracking error, the motion and whether it still moves.
    Status,
    /// Follow a trajectory file (checked like `check-trajectory`; an approach move from the
    /// pose held to its start).
    Move {
        /// The .toml or .csv trajectory.
        file: PathBuf,
        /// Replace the motion that is running instead of being refused.
        #[arg(long)]
        replace: bool,
    },
    /// Hold where the reference is now.
    Hold,
    /// Switch the controller, bumpless (psd, psd-projection, gpc, gpc-incremental).
    Controller {
        /// The controller.
        #[arg(value_parser = ["psd", "psd-projection", "gpc", "gpc-incremental", "gpc-constrained"])]
        name: String,
    },
    /// The PSD's reductive projection on or off (the paper's Fig. 8 switches it on at 15.8 s).
    Projection {
        /// on or off.
        #[arg(value_parser = ["on", "off"])]
        state: String,
    },
    /// Stop gracefully: ramp down, disable, close the recording, exit.
    Stop,
    /// Safe-stop at once.
    SafeStop,
}

pub fn ctl(a: CtlArgs) -> Result<ExitCode> {
    let socket = match (&a.socket, a.config.as_ref()) {
        (Some(s), _) => s.clone(),
        (None, Some(_)) => {
            let (cfg, _) = load_config(a.config.as_ref())?;
            match cfg.operator.socket {
                Some(s) => PathBuf::from(s),
                None => bail!("the configuration names no operator.socket: give --socket PATH"),
            }
        }
        (None, None) => {
            bail!("which daemon? give --socket PATH (or --config naming operator.socket)")
        }
    };
    let req = match &a.request {
        Request::Status => json!({"cmd": "status"}),
        Request::Move { file, replace } => {
            // Read here, as the user: the daemon opens no path a client names. Its name
            // (absolute, so that the daemon's status says which file) goes with it.
            let format = Format::of(file).ok_or_else(|| {
                anyhow::anyhow!(
                    "{}: a trajectory file is .toml (waypoints) or .csv (samples)",
                    file.display()
                )
            })?;
            let text = quartet_files::read_text(file, file::max_bytes(format), "trajectory file")?;
            let name = std::path::absolute(file).unwrap_or_else(|_| file.clone());
            json!({"cmd": "move", "name": name.display().to_string(), "text": text, "replace": replace})
        }
        Request::Hold => json!({"cmd": "hold"}),
        Request::Controller { name } => json!({"cmd": "controller", "name": name}),
        Request::Projection { state } => json!({"cmd": "projection", "on": state == "on"}),
        Request::Stop => json!({"cmd": "stop"}),
        Request::SafeStop => json!({"cmd": "safe-stop"}),
    };
    let line = req.to_string();
    if line.len() >= MAX_LINE {
        bail!(
            "the request would be {} bytes, more than the {MAX_LINE} the operator socket takes: \
             send a motion with fewer samples, or give the daemon the file as its --trajectory",
            line.len()
        );
    }
    let wait = match a.request {
        Request::Move { .. } => MOVE_TIMEOUT,
        _ => TIMEOUT,
    };
    let reply = ask(&socket, &line, wait)?;
    let mut out = std::io::stdout();
    if reply["ok"] != true {
        let why = reply["error"]
            .as_str()
            .unwrap_or("refused without a reason");
        let _ = writeln!(std::io::stderr(), "refused: {why}");
        return Ok(ExitCode::from(1));
    }
    let text = match &a.request {
        Request::Status => format!(
            "state {}  controller {}  running {:.3} s  cycles {}  error {:.3} mm  overruns {}\nmotion {}  {:.3} of {:.3} s{}\n",
            reply["state"].as_str().unwrap_or("?"),
            reply["controller"].as_str().unwrap_or("?"),
            reply["run_time_s"].as_f64().unwrap_or(0.0),
            reply["cycles"],
            reply["error_mm"].as_f64().unwrap_or(0.0),
            reply["overruns"],
            reply["motion"].as_str().unwrap_or("?"),
            reply["motion_time_s"].as_f64().unwrap_or(0.0),
            reply["motion_end_s"].as_f64().unwrap_or(0.0),
            if reply["moving"] == true { "  (moving)" } else { "  (holding)" }
        ),
        Request::Move { .. } => format!(
            "accepted: {} (approach {:.1} mm, {:.1}°)\n",
            reply["motion"].as_str().unwrap_or("?"),
            reply["approach_mm"].as_f64().unwrap_or(0.0),
            reply["approach_deg"].as_f64().unwrap_or(0.0)
        ),
        Request::Controller { .. } | Request::Projection { .. } => format!(
            "accepted: controller {}\n",
            reply["controller"].as_str().unwrap_or("?")
        ),
        _ => "accepted\n".into(),
    };
    out.write_all(text.as_bytes())
        .and_then(|()| out.flush())
        .context("writing standard output")?;
    Ok(ExitCode::SUCCESS)
}

/// One request and its reply over the socket, within `wait`.
fn ask(socket: &std::path::Path, line: &str, wait: Duration) -> Result<Value> {
    let name = socket.display();
    let mut s = UnixStream::connect(socket).map_err(|e| match e.kind() {
        std::io::ErrorKind::PermissionDenied => anyhow::anyhow!(
            "permission denied on {name}: the socket is for the daemon's user and group (mode 0660); run as a member of its group"
        ),
        std::io::ErrorKind::NotFound | std::io::ErrorKind::ConnectionRefused => anyhow::anyhow!(
            "no daemon answers on {name} (is quartet run/demo --socket running?): {e}"
        ),
        _ => anyhow::anyhow!("cannot connect to {name}: {e}"),
    })?;
    s.set_read_timeout(Some(wait))?;
    s.set_write_timeout(Some(wait))?;
    s.write_all(line.as_bytes())
        .and_then(|()| s.write_all(b"\n"))
        .with_context(|| format!("sending to {name}"))?;
    let mut reply = String::new();
    BufReader::new(&s)
        .take(1 << 20)
        .read_line(&mut reply)
        .with_context(|| format!("no reply from {name} within {} s", wait.as_secs()))?;
    if reply.is_empty() {
        bail!("{name} closed the connection without a reply");
    }
    serde_json::from_str(&reply).with_context(|| format!("{name} replied {reply:?}, not JSON"))
}
