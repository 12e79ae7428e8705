//! `vnav launch`: starts, watches and restarts services by their policy.

use std::time::Duration;

use vnav_tests::{Proc, bin, cmd, unique_vehicle};

/// Writes a deploy file for vehicle `v` with `services` (TOML `[[service]]` tables; `{peer}`
/// stands for the vnav-testpeer binary) and starts `vnav launch` on it.
fn launch(tag: &str, v: &str, services: &str, for_s: u32) -> Proc {
    let dir = std::env::temp_dir().join(format!("vnav-launch-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("deploy")).unwrap();
    let deploy = dir.join("deploy/test.toml");
    let body = format!("[deploy]\nname = \"{tag}\"\nvehicle = \"{v}\"\n{}", services.replace("{peer}", &bin("vnav-testpeer").display().to_string()));
    std::fs::write(&deploy, body).unwrap();
    let mut c = cmd("vnav", v);
    c.arg("launch").arg(&deploy).args(["--for", &for_s.to_string()]);
    Proc::spawn(c, "launch")
}

/// The pid of `service` from the launcher's log.
fn service_pid(launch: &mut Proc, service: &str) -> i32 {
    let prefix = format!("launch: started {service} (pid ");
    (0..200)
        .find_map(|_| {
            std::thread::sleep(Duration::from_millis(50));
            launch.stderr().iter().find_map(|l| l.strip_prefix(prefix.as_str()).and_then(|r| r.trim_end_matches(')').parse::<i32>().ok()))
        })
        .unwrap_or_else(|| panic!("launcher did not log the pid of {service}"))
}

#[test]
fn launcher_restarts_a_killed_service_and_logs_it() {
    let v = unique_vehicle("la");
    let mut launch = launch(
        "restart",
        &v,
        r#"
        [[service]]
        name = "poser"
        command = "{peer}"
        args = ["pub-pose", "0", "50"]
        restart = "on-failure"
        restart_delay_ms = 100
        max_restarts = 3
        [[service]]
        name = "oneshot"
        command = "/bin/true"
        restart = "on-failure"
        "#,
        20,
    );

    let mut s = cmd("vnav-testpeer", &v);
    s.args(["sub-pose", "0"]);
    let sub = Proc::spawn(s, "sub");
    sub.expect_ready();
    assert!(sub.wait_for(Duration::from_secs(10), |l| l.starts_with("pose ")).is_some(), "launched service publishes nothing");

    // Kill the service with SIGKILL.
    let pid = service_pid(&mut launch, "poser");
    unsafe { libc::kill(pid, libc::SIGKILL) };
    // The restarted instance starts its numbering from 0 again.
    let (_, took) = sub
        .wait_for(Duration::from_secs(5), |l| l == "pose 0" || l == "pose 1")
        .expect("service was not restarted");
    assert!(took < Duration::from_secs(2), "restart took {took:?}");
    assert!(launch.wait_stderr(Duration::from_secs(2), "poser exited (signal 9)"), "{:?}", launch.stderr());
    assert!(launch.wait_stderr(Duration::from_secs(2), "restarted poser"), "{:?}", launch.stderr());
    let log = launch.stderr().join("\n");
    // A clean exit under on-failure is not restarted.
    assert!(log.contains("oneshot exited (exit code 0)"), "{log}");
    assert!(!log.contains("restarted oneshot"), "{log}");
    launch.terminate();
}

/// The nice value of a process (field 19 of /proc/PID/stat), or None if it is gone.
fn nice_of(pid: i32) -> Option<i64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // After the parenthesised command name: state is field 3, nice field 19.
    let rest = &stat[stat.rfind(')')? + 2..];
    rest.split_whitespace().nth(16)?.parse().ok()
}

#[test]
fn services_run_at_their_priority_and_die_with_a_killed_launcher() {
    let v = unique_vehicle("ln");
    let mut launch = launch(
        "nice",
        &v,
        r#"
        [[service]]
        name = "poser"
        command = "{peer}"
        args = ["pub-pose", "0", "50"]
        nice = 7
        "#,
        30,
    );
    let pid = service_pid(&mut launch, "poser");
    assert_eq!(nice_of(pid), Some(7), "the service does not run at nice 7");
    // kill -9 of the launcher: no orphan goes on running.
    launch.kill9();
    let gone = (0..100).any(|_| {
        std::thread::sleep(Duration::from_millis(50));
        // A zombie (state Z) until reaped by init counts as gone.
        std::fs::read_to_string(format!("/proc/{pid}/stat")).map_or(true, |s| s[s.rfind(')').unwrap() + 2..].starts_with('Z'))
    });
    assert!(gone, "the service outlived its launcher");
}
