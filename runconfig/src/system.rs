//! How a run is spread over processes.

use crate::InvalidConfig;
use serde::{Deserialize, Serialize};

/// How far actors may run ahead of the learner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum SyncMode {
    /// Each actor step waits for the learner to have taken in the previous
    /// one and updated on it: with one actor the run repeats the
    /// single-process trainer bit for bit.
    Lockstep,
    /// Actors together may run up to `max_lead` env steps ahead of the
    /// transitions the learner has taken in and trained on.
    Bounded {
        /// The lead in env steps over all actors.
        max_lead: u64,
    },
}

/// Processes and channels of a distributed run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SystemConfig {
    /// Training actors, on the learner's host and on others.
    pub actors: u32,
    /// Flow control between actors and learner.
    pub sync: SyncMode,
    /// Publish params every this many updates.
    pub params_every: u64,
    /// Actors on other hosts (none: every actor on the learner's host).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub remote: Option<RemoteConfig>,
}

impl Default for SystemConfig {
    fn default() -> Self {
        SystemConfig { actors: 1, sync: SyncMode::Bounded { max_lead: 64 }, params_every: 1, remote: None }
    }
}

/// One host that runs actors of the run, through one agent.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RemoteHost {
    /// Its name: what the launch command reaches it by, and its certificate's name.
    pub name: String,
    /// Actors it runs.
    pub actors: u32,
}

/// Actors on other hosts, and how they are reached and started.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RemoteConfig {
    /// The one address the learner listens on and the hosts connect to (`IP:port`).
    pub listen: String,
    /// The hosts, in order: their actors take the ids after the learner host's, in this order.
    pub hosts: Vec<RemoteHost>,
    /// How an agent is started on a host: `ssh`, `srun`, or a command with `{host}` and
    /// `{command}` in it.
    pub launch: String,
    /// The `anf` binary on the hosts.
    pub remote_anf: String,
    /// The most params snapshots a second that cross one host's link, pushes and pulls of all
    /// its actors together (lockstep: every version).
    pub params_hz: u32,
    /// A host whose agent is gone this many seconds has its actors placed on the learner's host.
    pub host_timeout_secs: u64,
    /// The user gave the host timeout: a host whose agent fails to start before it ever joined
    /// has its actors run on the learner's host too (otherwise the run stops with the failure).
    #[serde(default)]
    pub fall_back: bool,
    /// The run's certificates (`ca.pem`, `anf-learner.pem`, ...) when the user gives them;
    /// otherwise each launch makes them in the run folder's `tls/`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tls_dir: Option<String>,
}

impl RemoteConfig {
    /// The listen address.
    pub fn listen_address(&self) -> Result<std::net::SocketAddr, InvalidConfig> {
        let address: std::net::SocketAddr = self.listen.parse().map_err(|_| {
            InvalidConfig::Remote(format!(
                "listen address {:?} is not IP:port (for example 10.0.0.5:7447)",
                self.listen
            ))
        })?;
        if address.ip().is_unspecified() || address.port() == 0 {
            return Err(InvalidConfig::Remote(format!(
                "listen address {address} is not one address: give the IP and port the hosts reach this one by \
                 (anf never listens on every interface)"
            )));
        }
        Ok(address)
    }

    /// Actors on other hosts.
    pub fn actors(&self) -> u32 {
        self.hosts.iter().map(|h| h.actors).sum()
    }

    fn validate(&self, actors: u32) -> Result<(), InvalidConfig> {
        self.listen_address()?;
        let remote = |message: String| Err(InvalidConfig::Remote(message));
        if self.hosts.is_empty() {
            return remote("no remote hosts".to_owned());
        }
        for (i, host) in self.hosts.iter().enumerate() {
            let key_safe = !host.name.is_empty()
                && host.name.len() <= 64
                && host.name.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
            if !key_safe {
                return remote(format!("host name {:?} is not 1..=64 of A-Z a-z 0-9 - _ .", host.name));
            }
            if host.actors == 0 {
                return remote(format!("host {} runs no actors: give HOST:N with N >= 1", host.name));
            }
            if self.hosts[..i].iter().any(|h| h.name == host.name) {
                return remote(format!("host {} is given twice: give HOST:N once, with all its actors", host.name));
            }
        }
        if self.actors() > actors {
            return remote(format!("the hosts run {} actors, more than the run's {actors}", self.actors()));
        }
        if self.params_hz == 0 {
            return Err(InvalidConfig::Zero { field: "params_hz" });
        }
        if self.launch.trim().is_empty() || self.remote_anf.trim().is_empty() {
            return remote("the launch command and the remote anf binary must not be empty".to_owned());
        }
        Ok(())
    }

    /// The shortest time between two params snapshots to one remote actor: a host's actors
    /// share its [`RemoteConfig::params_hz`], so the host with the most actors sets it.
    pub fn params_interval(&self) -> std::time::Duration {
        let most = self.hosts.iter().map(|h| h.actors).max().unwrap_or(1).max(1);
        std::time::Duration::from_secs_f64(f64::from(most) / f64::from(self.params_hz.max(1)))
    }

    /// The host of actor `actor_id` (`None`: the learner's host), given the run's `actors`.
    pub fn host_of(&self, actor_id: u32, actors: u32) -> Option<&RemoteHost> {
        let mut first = actors - self.actors();
        for host in &self.hosts {
            if (first..first + host.actors).contains(&actor_id) {
                return Some(host);
            }
            first += host.actors;
        }
        None
    }
}

impl SystemConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), InvalidConfig> {
        if !(1..=1024).contains(&self.actors) {
            return Err(InvalidConfig::Actors(self.actors));
        }
        if self.params_every == 0 {
            return Err(InvalidConfig::Zero { field: "params_every" });
        }
        let lockstep = |rule, found| Err(InvalidConfig::Lockstep { rule, found });
        match self.sync {
            SyncMode::Lockstep if self.actors != 1 => lockstep("exactly 1 actor", u64::from(self.actors)),
            SyncMode::Lockstep if self.params_every != 1 => lockstep("params_every = 1", self.params_every),
            SyncMode::Bounded { max_lead: 0 } => Err(InvalidConfig::Zero { field: "max_lead" }),
            _ => self.remote.as_ref().map_or(Ok(()), |r| r.validate(self.actors)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn remote(listen: &str, hosts: &[(&str, u32)]) -> RemoteConfig {
        RemoteConfig {
            listen: listen.to_owned(),
            hosts: hosts
                .iter()
                .map(|(name, actors)| RemoteHost { name: (*name).to_owned(), actors: *actors })
                .collect(),
            launch: "ssh".to_owned(),
            remote_anf: "anf".to_owned(),
            params_hz: 20,
            host_timeout_secs: 30,
            fall_back: false,
            tls_dir: None,
        }
    }

    #[test]
    fn remote_actors_take_the_ids_after_the_local_ones() {
        let r = remote("10.0.0.5:7447", &[("b", 2), ("c", 1)]);
        let hosts: Vec<Option<&str>> = (0..5).map(|id| r.host_of(id, 5).map(|h| h.name.as_str())).collect();
        assert_eq!(hosts, [None, None, Some("b"), Some("b"), Some("c")]);
        assert_eq!(r.validate(5), Ok(()));
    }

    #[test]
    fn bad_remote_settings_are_refused_with_what_to_do() {
        let message = |r: RemoteConfig, actors| r.validate(actors).unwrap_err().to_string();
        assert!(message(remote("0.0.0.0:7447", &[("b", 1)]), 2).contains("never listens on every interface"));
        assert!(message(remote("10.0.0.5", &[("b", 1)]), 2).contains("is not IP:port"));
        assert!(message(remote("10.0.0.5:7447", &[("b", 3)]), 2).contains("more than the run's 2"));
        assert!(message(remote("10.0.0.5:7447", &[("b/c", 1)]), 2).contains("is not 1..=64 of"));
        assert!(message(remote("10.0.0.5:7447", &[("b", 1), ("b", 1)]), 2).contains("given twice"));
        assert!(message(remote("10.0.0.5:7447", &[("b", 0)]), 2).contains("runs no actors"));
        assert!(message(remote("10.0.0.5:7447", &[]), 2).contains("no remote hosts"));
    }
}
