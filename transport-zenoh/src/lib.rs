//! anf's transport between hosts: `protocol`'s records over zenoh, for actors
//! on other machines ([`ZenohActor`]) and the learner that serves them
//! ([`ZenohLearner`], the run's router), with the launcher's and the agents'
//! control channels ([`control`]).
//!
//! **For**: delivery made exact end to end (batches keyed by actor,
//! generation and env step; acknowledgements; resends; duplicates and gaps
//! counted, never silent), newest-only params at a bounded rate with pulls by
//! late joiners and lockstep actors, progress, heartbeats and liveliness,
//! mutual TLS with per-run certificates ([`make_run_certificates`]) and an
//! ACL by certificate name and role ([`Members`]). The only crate that talks to zenoh.
//! **Not for**: the records themselves (`protocol`), actors on the learner's
//! own host (`transport-shm`), or what the processes do.

mod acl;
mod actor;
pub mod control;
mod keys;
mod learner;
mod net;
mod records;
mod resend;
pub mod signals;
mod tls;

pub use acl::{HostMember, Members};
pub use actor::{BATCH, DeliveryCounts, JoinError, RemoteActor, ZenohActor};
pub use keys::Keys;
pub use learner::{GENERATIONS_KEPT, QUEUE_BYTES, RemoteLearner, StreamCounts, ZenohLearner, max_message};
pub use net::{CONNECT_TIMEOUT, NetError, TlsFiles, certificate_name, client_config, router_config};
pub use records::{Ack, BatchHeader, Hello};
pub use tls::{make_run_certificates, tls_dir};
