//! Helpers for tests of crates that write run folders (the `test-support` feature).

/// A tmpfs mounted over a folder for one test (a real full disk), unmounted when dropped.
pub struct Tmpfs(std::path::PathBuf);

impl Tmpfs {
    /// `None` without the right to mount (root).
    pub fn mount(dir: &std::path::Path, size: &str) -> Option<Tmpfs> {
        let status = std::process::Command::new("mount").args(["-t", "tmpfs", "-o", size, "tmpfs"]).arg(dir).status();
        status.is_ok_and(|s| s.success()).then(|| Tmpfs(dir.to_owned()))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
    }
}
