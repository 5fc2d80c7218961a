//! Two "hosts" on one machine for the multi-host tests: network namespaces A (learner and
//! launcher) and B (the agent and its actors) joined by a veth pair 10.77.0.1/30 ⇄
//! 10.77.0.2/30, with host B's `/dev/shm` and `/tmp` bound to folders of the test so that
//! shared memory cannot quietly bypass the network (and so the test can see what host B
//! leaves behind). Without root or `ip netns`, the same tests run on loopback.
//!
//! Only addresses inside the namespaces created here (or loopback) are ever used.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

static NEXT: AtomicU32 = AtomicU32::new(0);

/// Host A's address in the namespaces (the learner listens here).
const ADDRESS_A: &str = "10.77.0.1";
const ADDRESS_B: &str = "10.77.0.2";
const PORT: u16 = 7447;

/// The two hosts of a test; dropping it kills what is left in them and removes them.
pub struct TwoHosts {
    /// Namespace names (A, B), `None` on loopback.
    names: Option<(String, String)>,
    veth_a: String,
    veth_b: String,
    port: u16,
    dir: PathBuf,
}

fn ip(args: &[&str]) -> Result<(), String> {
    let output = Command::new("ip").args(args).output().map_err(|e| format!("ip: {e}"))?;
    if output.status.success() {
        Ok(())
    } else {
        Err(format!("ip {}: {}", args.join(" "), String::from_utf8_lossy(&output.stderr).trim()))
    }
}

fn free_loopback_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

impl TwoHosts {
    /// Namespaces if this machine allows them, else loopback; says which on stderr. Host B's
    /// folders and its launch script go in `dir`.
    pub fn new(dir: &Path) -> TwoHosts {
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let tag = format!("{}{n}", std::process::id() % 100_000);
        let (a, b) = (format!("anf{tag}a"), format!("anf{tag}b"));
        let veth_a = format!("va{tag}");
        let veth_b = format!("vb{tag}");
        for sub in ["shm", "tmp"] {
            std::fs::create_dir_all(dir.join("hostb").join(sub)).unwrap();
        }
        let made = (|| {
            // Host B gets a /tmp of its own: a checkout under the temp dir would be invisible there.
            if crate::anf_bin().starts_with(std::env::temp_dir()) {
                return Err(format!(
                    "the anf binary is under {}, which host B's own /tmp hides",
                    std::env::temp_dir().display()
                ));
            }
            ip(&["netns", "add", &a])?;
            ip(&["netns", "add", &b])?;
            ip(&["link", "add", &veth_a, "netns", &a, "type", "veth", "peer", "name", &veth_b, "netns", &b])?;
            ip(&["-n", &a, "addr", "add", &format!("{ADDRESS_A}/30"), "dev", &veth_a])?;
            ip(&["-n", &b, "addr", "add", &format!("{ADDRESS_B}/30"), "dev", &veth_b])?;
            for (ns, dev) in [(&a, &veth_a), (&b, &veth_b)] {
                ip(&["-n", ns, "link", "set", dev, "up"])?;
                ip(&["-n", ns, "link", "set", "lo", "up"])?;
            }
            Ok::<(), String>(())
        })();
        let hosts = match made {
            Ok(()) => {
                eprintln!("hosts: namespaces {a} ({ADDRESS_A}) and {b} ({ADDRESS_B})");
                TwoHosts { names: Some((a, b)), veth_a, veth_b, port: PORT, dir: dir.to_owned() }
            }
            Err(why) => {
                let _ = ip(&["netns", "del", &a]);
                let _ = ip(&["netns", "del", &b]);
                eprintln!("hosts: on loopback (no network namespaces here: {why})");
                TwoHosts { names: None, veth_a, veth_b, port: free_loopback_port(), dir: dir.to_owned() }
            }
        };
        hosts.write_launch_script();
        hosts
    }

    /// Whether the hosts are namespaces (not loopback).
    pub fn isolated(&self) -> bool {
        self.names.is_some()
    }

    /// The address the learner listens on.
    pub fn listen(&self) -> String {
        let ip = if self.isolated() { ADDRESS_A } else { "127.0.0.1" };
        format!("{ip}:{}", self.port)
    }

    fn script(&self) -> PathBuf {
        self.dir.join("hostb").join("launch.sh")
    }

    /// `anf train --launch`'s template that runs an agent on host B.
    pub fn launch(&self) -> String {
        format!("{} {{command}}", self.script().display())
    }

    fn write_launch_script(&self) {
        let hostb = self.dir.join("hostb");
        let body = match &self.names {
            Some((_, b)) => format!(
                "#!/bin/sh\nexec ip netns exec {b} unshare --mount --propagation private sh -c \
                 'mount --bind \"$0/shm\" /dev/shm && mount --bind \"$0/tmp\" /tmp && exec \"$@\"' {} \"$@\"\n",
                hostb.display()
            ),
            None => "#!/bin/sh\nexec \"$@\"\n".to_owned(),
        };
        let path = self.script();
        std::fs::write(&path, body).unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
    }

    /// `program` to run on host A.
    pub fn on_a(&self, program: &Path) -> Command {
        match &self.names {
            Some((a, _)) => {
                let mut command = Command::new("ip");
                command.args(["netns", "exec", a]).arg(program);
                command
            }
            None => Command::new(program),
        }
    }

    /// `program` to run on host B (its own network, `/dev/shm` and `/tmp`).
    pub fn on_b(&self, program: &Path) -> Command {
        let mut command = Command::new(self.script());
        command.arg(program);
        command
    }

    /// Host B's `/dev/shm` and `/tmp`, as seen from here.
    pub fn host_b_dirs(&self) -> [PathBuf; 2] {
        ["shm", "tmp"].map(|sub| self.dir.join("hostb").join(sub))
    }

    /// Takes the link between the hosts down (true) or up (false); a no-op on loopback,
    /// which returns false.
    pub fn set_link_down(&self, down: bool) -> bool {
        let Some((a, _)) = &self.names else { return false };
        ip(&["-n", a, "link", "set", &self.veth_a, if down { "down" } else { "up" }]).unwrap();
        true
    }

    /// Bytes host A has sent over the link so far (`None` on loopback).
    pub fn sent_by_a(&self) -> Option<u64> {
        let (a, _) = self.names.as_ref()?;
        let output = Command::new("ip")
            .args(["netns", "exec", a, "cat", &format!("/sys/class/net/{}/statistics/tx_bytes", self.veth_a)])
            .output()
            .unwrap();
        assert!(output.status.success(), "tx_bytes of {}", self.veth_a);
        Some(String::from_utf8_lossy(&output.stdout).trim().parse().unwrap())
    }

    /// Limits both directions of the link to `kbit` kbit/s with token buckets; false on
    /// loopback.
    pub fn limit_rate(&self, kbit: u32) -> bool {
        let Some((a, b)) = &self.names else { return false };
        for (ns, dev) in [(a, &self.veth_a), (b, &self.veth_b)] {
            let status = Command::new("ip")
                .args(["netns", "exec", ns, "tc", "qdisc", "add", "dev", dev, "root", "tbf"])
                .args(["rate", &format!("{kbit}kbit"), "burst", "256kbit", "latency", "50ms"])
                .status()
                .unwrap();
            assert!(status.success(), "tc qdisc tbf on {dev}");
        }
        true
    }

    /// Lifts [`TwoHosts::limit_rate`]'s limits.
    pub fn clear_rate(&self) {
        let Some((a, b)) = &self.names else { return };
        for (ns, dev) in [(a, &self.veth_a), (b, &self.veth_b)] {
            let status = Command::new("ip")
                .args(["netns", "exec", ns, "tc", "qdisc", "del", "dev", dev, "root"])
                .status()
                .unwrap();
            assert!(status.success(), "tc qdisc del on {dev}");
        }
    }

    /// Pids still running in host A and host B (empty on loopback: see the callers' own checks).
    pub fn pids(&self) -> [Vec<u32>; 2] {
        let Some((a, b)) = &self.names else { return [vec![], vec![]] };
        [a, b].map(|ns| {
            let output = Command::new("ip").args(["netns", "pids", ns]).output().unwrap();
            String::from_utf8_lossy(&output.stdout).split_whitespace().filter_map(|p| p.parse().ok()).collect()
        })
    }

    /// Waits up to `limit` for both hosts to hold no process; returns what is left.
    pub fn wait_empty(&self, limit: Duration) -> [Vec<u32>; 2] {
        let deadline = Instant::now() + limit;
        loop {
            let pids = self.pids();
            if pids.iter().all(Vec::is_empty) || Instant::now() > deadline {
                return pids;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Whether process `pid` runs on host B (always true on loopback).
    pub fn on_host_b(&self, pid: u32) -> bool {
        use std::os::unix::fs::MetadataExt;
        let Some((_, b)) = &self.names else { return true };
        let inode = |path: String| std::fs::metadata(path).map(|m| m.ino()).ok();
        inode(format!("/proc/{pid}/ns/net")).is_some_and(|ino| Some(ino) == inode(format!("/run/netns/{b}")))
    }

    /// What host B left in its `/dev/shm` and `/tmp`.
    pub fn host_b_leftovers(&self) -> Vec<String> {
        self.host_b_dirs()
            .iter()
            .flat_map(|d| std::fs::read_dir(d).unwrap().map(|e| e.unwrap().path().display().to_string()))
            .collect()
    }
}

impl Drop for TwoHosts {
    fn drop(&mut self) {
        for pid in self.pids().into_iter().flatten() {
            let _ = Command::new("kill").args(["-9", &pid.to_string()]).status();
        }
        if let Some((a, b)) = &self.names {
            let _ = ip(&["netns", "del", a]);
            let _ = ip(&["netns", "del", b]);
        }
    }
}
