//! `vnav launch deploy/<setup>.toml`: starts the services a deploy file
//! lists, watches them, restarts those that die by their restart policy
//! (never / on-failure / always, with a delay and a maximum, like dora's),
//! and logs every restart. Before a restart the dead process's iceoryx2
//! resources are swept, so the new instance never meets stale shared memory.
//!
//! Each child's stderr and stdout lines are prefixed with its name.

use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use serde::Deserialize;

#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Restart {
    Never,
    #[default]
    OnFailure,
    Always,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServiceSpec {
    pub name: String,
    /// A binary name (looked up beside `vnav` first, then on PATH) or a path.
    pub command: String,
    #[serde(default)]
    pub args: Vec<String>,
    /// The service's TOML config, relative to the deploy file.
    pub config: Option<PathBuf>,
    #[serde(default)]
    pub restart: Restart,
    #[serde(default = "default_delay")]
    pub restart_delay_ms: u64,
    #[serde(default = "default_max")]
    pub max_restarts: u32,
    #[serde(default)]
    pub env: HashMap<String, String>,
    /// Overrides of keys of the service's config (merged over `config`), passed as
    /// `VNAV_CONFIG_SET`: `set = { step_on = "pose" }`.
    #[serde(default)]
    pub set: toml::Table,
    /// When this service exits on its own, the launch ends (a mission runner).
    #[serde(default)]
    pub finish: bool,
    /// Scheduling priority (nice, -20..19): the flight-critical chain camera → VO →
    /// controller → gateway runs above the rest of the machine (a build, a recorder), as an
    /// on-board computer would run it. Negative values need root (CAP_SYS_NICE); without it
    /// the service runs at the default priority, with one log line.
    pub nice: Option<i32>,
}

fn default_delay() -> u64 {
    200
}
fn default_max() -> u32 {
    20
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeployHeader {
    pub name: String,
    #[serde(default = "default_vehicle")]
    pub vehicle: String,
    #[serde(default)]
    pub description: String,
}

fn default_vehicle() -> String {
    "sim".into()
}

#[derive(Clone, Debug, Deserialize)]
pub struct DeployFile {
    pub deploy: DeployHeader,
    /// Other tables (`[link]`, `[mission]`, ...) are for other tools and ignored here.
    #[serde(default, rename = "service")]
    pub services: Vec<ServiceSpec>,
}

impl DeployFile {
    pub fn load(path: &Path) -> Result<DeployFile> {
        let d: DeployFile = vnav_bus::config::load_toml(path)?;
        let mut seen = std::collections::HashSet::new();
        for s in &d.services {
            if !seen.insert(&s.name) {
                bail!("{}: service {:?} listed twice", path.display(), s.name);
            }
        }
        Ok(d)
    }
}

/// Finds a service binary: beside the running `vnav` (a cargo target dir or
/// an install prefix), else on PATH.
pub fn resolve_command(cmd: &str) -> PathBuf {
    let p = Path::new(cmd);
    if p.components().count() > 1 {
        return p.to_path_buf();
    }
    if let Ok(exe) = std::env::current_exe() {
        if let Some(dir) = exe.parent() {
            for d in [dir, dir.parent().unwrap_or(dir)] {
                let c = d.join(cmd);
                if c.is_file() {
                    return c;
                }
            }
        }
    }
    p.to_path_buf()
}

struct Running {
    spec: ServiceSpec,
    child: Option<Child>,
    restarts: u32,
    restart_at: Option<Instant>,
    gave_up: bool,
}

fn spawn(spec: &ServiceSpec, base: &Path, vehicle: &str, restarts: u32) -> Result<Child> {
    let mut cmd = Command::new(resolve_command(&spec.command));
    cmd.args(&spec.args)
        .current_dir(base)
        .env("VNAV_VEHICLE", vehicle)
        .env("VNAV_RESTARTS", restarts.to_string())
        .envs(&spec.env)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    if let Some(c) = &spec.config {
        cmd.env("VNAV_CONFIG", base.join(c));
    }
    if !spec.set.is_empty() {
        cmd.env(vnav_bus::config::OVERRIDES_ENV, inline_table(&spec.set));
    }
    let nice = match spec.nice.map(|n| n.clamp(-20, 19)) {
        Some(n) if n < 0 && unsafe { libc::geteuid() } != 0 => {
            eprintln!("launch: {}: nice {n} needs root; it runs at the default priority", spec.name);
            None
        }
        n => n,
    };
    {
        use std::os::unix::process::CommandExt;
        // In the child before exec. The service dies with the launcher (a launcher killed
        // with -9 leaves no orphans flying a vehicle); and its priority, set here because
        // Linux priorities are per thread and every thread the service starts inherits this one's.
        unsafe {
            cmd.pre_exec(move || {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                if let Some(n) = nice {
                    libc::setpriority(libc::PRIO_PROCESS, 0, n);
                }
                Ok(())
            });
        }
    }
    let mut child = cmd.spawn().with_context(|| format!("starting {} ({})", spec.name, spec.command))?;
    for stream in [child.stdout.take().map(|s| Box::new(s) as Box<dyn std::io::Read + Send>), child.stderr.take().map(|s| Box::new(s) as _)]
        .into_iter()
        .flatten()
    {
        let name = spec.name.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stream).lines().map_while(Result::ok) {
                eprintln!("[{name}] {line}");
            }
        });
    }
    Ok(child)
}

/// `{ a = 1, b = { c = "x" } }` without the braces: one line for an environment variable.
pub fn inline_table(t: &toml::Table) -> String {
    t.iter().map(|(k, v)| format!("{k} = {v}")).collect::<Vec<_>>().join(", ")
}

fn describe_exit(status: std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (_, Some(s)) => format!("signal {s}"),
        _ => "unknown status".into(),
    }
}

/// Paths inside a deploy file are relative to the project root: the parent
/// of the nearest enclosing `deploy/` directory (else the file's directory).
pub fn project_root(deploy_file: &Path) -> PathBuf {
    let abs = std::fs::canonicalize(deploy_file).unwrap_or_else(|_| deploy_file.to_path_buf());
    for a in abs.ancestors().skip(1) {
        if a.file_name().is_some_and(|n| n == "deploy") {
            return a.parent().unwrap_or(a).to_path_buf();
        }
    }
    abs.parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("."))
}

/// `vnav launch`: start, watch and restart the services of a deploy file.
#[derive(clap::Args, Debug)]
pub struct Args {
    pub deploy: PathBuf,
    /// Stop after this many seconds (default: until Ctrl-C or a finishing service ends).
    #[arg(long = "for")]
    pub for_secs: Option<f64>,
}

/// `vnav launch`; exits 1 when the finishing service failed.
pub fn main(a: &Args) -> Result<()> {
    if !launch(&a.deploy, a.for_secs.map(Duration::from_secs_f64))? {
        std::process::exit(1);
    }
    Ok(())
}

/// Runs a deploy file until SIGINT/SIGTERM, until a `finish` service exits,
/// or for `duration` when given. Returns the finishing service's success.
pub fn launch(path: &Path, duration: Option<Duration>) -> Result<bool> {
    let deploy = DeployFile::load(path)?;
    let root = project_root(path);
    let stop = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, stop.clone())?;
    signal_hook::flag::register(signal_hook::consts::SIGTERM, stop.clone())?;
    run(&deploy, &root, duration, &stop)
}

/// Runs `deploy` (paths relative to `root`) until `stop` is set, until a `finish` service
/// exits, or for `duration`; then stops every service. `vnav fly` runs it on a thread of its
/// own beside the mission it flies.
pub fn run(deploy: &DeployFile, root: &Path, duration: Option<Duration>, stop: &AtomicBool) -> Result<bool> {
    let root = root.to_path_buf();
    let vehicle = deploy.deploy.vehicle.clone();
    let sweeper = vnav_bus::Bus::new("launcher", &vehicle)?;
    eprintln!("launch: {} ({} services, vehicle {vehicle}) {}", deploy.deploy.name, deploy.services.len(), deploy.deploy.description);

    let mut running = Vec::new();
    for spec in &deploy.services {
        let child = spawn(spec, &root, &vehicle, 0)?;
        eprintln!("launch: started {} (pid {})", spec.name, child.id());
        running.push(Running { spec: spec.clone(), child: Some(child), restarts: 0, restart_at: None, gave_up: false });
    }
    let started = Instant::now();
    let mut outcome = true;
    'watch: while !stop.load(Ordering::Relaxed) && duration.is_none_or(|d| started.elapsed() < d) {
        std::thread::sleep(Duration::from_millis(20));
        for r in running.iter_mut() {
            if let Some(child) = &mut r.child {
                if let Some(status) = child.try_wait()? {
                    r.child = None;
                    let failed = !status.success();
                    eprintln!("launch: {} exited ({})", r.spec.name, describe_exit(status));
                    if r.spec.finish {
                        outcome = !failed;
                        break 'watch;
                    }
                    let again = match r.spec.restart {
                        Restart::Never => false,
                        Restart::OnFailure => failed,
                        Restart::Always => true,
                    };
                    if again && r.restarts < r.spec.max_restarts {
                        r.restart_at = Some(Instant::now() + Duration::from_millis(r.spec.restart_delay_ms));
                    } else if again {
                        eprintln!("launch: {} reached max_restarts = {}, not restarting", r.spec.name, r.spec.max_restarts);
                        r.gave_up = true;
                    }
                }
            }
            if r.restart_at.is_some_and(|t| Instant::now() >= t) {
                r.restart_at = None;
                r.restarts += 1;
                let swept = sweeper.node().try_cleanup_dead_nodes();
                let child = spawn(&r.spec, &root, &vehicle, r.restarts)?;
                eprintln!(
                    "launch: restarted {} (pid {}, restart {}/{}, swept {} dead nodes)",
                    r.spec.name,
                    child.id(),
                    r.restarts,
                    r.spec.max_restarts,
                    swept.cleanups
                );
                r.child = Some(child);
            }
        }
    }
    shutdown(&mut running);
    Ok(outcome)
}

/// SIGTERM to every child, SIGKILL after 3 s to those still there.
fn shutdown(running: &mut [Running]) {
    for r in running.iter() {
        if let Some(c) = &r.child {
            // SAFETY: plain kill(2) on our own child's pid.
            unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
        }
    }
    let deadline = Instant::now() + Duration::from_secs(3);
    for r in running.iter_mut() {
        if let Some(c) = &mut r.child {
            while Instant::now() < deadline {
                if let Ok(Some(_)) = c.try_wait() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            if !matches!(c.try_wait(), Ok(Some(_))) {
                eprintln!("launch: {} did not stop in 3 s, killing it", r.spec.name);
                let _ = c.kill();
                let _ = c.wait();
            }
        }
    }
    eprintln!("launch: stopped");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_a_deploy_file() {
        let d: DeployFile = toml::from_str(
            r#"
            [deploy]
            name = "t"
            [[service]]
            name = "a"
            command = "vnav-bridge"
            restart = "always"
            [[service]]
            name = "b"
            command = "/bin/true"
            [link]
            mode = "peer"
            "#,
        )
        .unwrap();
        assert_eq!(d.deploy.vehicle, "sim");
        assert_eq!(d.services[0].restart, Restart::Always);
        assert_eq!(d.services[1].restart, Restart::OnFailure);
        assert_eq!(d.services[1].restart_delay_ms, 200);
        assert!(toml::from_str::<DeployFile>("[deploy]\nname='x'\n[[service]]\nname='a'\ncommand='x'\nrestart='sometimes'").is_err());
    }

    #[test]
    fn config_overrides_travel_as_one_inline_table() {
        let d: DeployFile = toml::from_str(
            "[deploy]\nname = 't'\n[[service]]\nname = 'c'\ncommand = 'x'\nset = { step_on = 'pose', pid = { kp = 2.5 }, list = [1, 2] }\n",
        )
        .unwrap();
        let line = inline_table(&d.services[0].set);
        let back = vnav_bus::config::parse_overrides(&line).unwrap();
        assert_eq!(back, d.services[0].set, "{line}");
    }
}
