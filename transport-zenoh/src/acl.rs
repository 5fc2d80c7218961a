//! The learner's access control: who may join a run's network, and what each role may send and
//! receive there, deny by default. The learner is the router itself (its own messages are not
//! a peer's); the launcher sends control and the agents' commands, and hears heartbeats,
//! states and liveliness; a host's agent and its actors (one certificate) send transitions,
//! heartbeats, states and liveliness under their own host's keys only, and hear the learner's
//! params, progress, control, acks and hello. So a host cannot stop the run, publish params,
//! acknowledge another host's actors, command another agent or answer as the learner.

use crate::keys::Keys;

/// A remote host of the run, as the ACL sees it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HostMember {
    /// Its name (the agent's keys are under it).
    pub host: String,
    /// The certificate name its agent and actors show.
    pub certificate: String,
    /// The actor ids it runs (their transitions, acks and heartbeats are its keys).
    pub actors: Vec<u32>,
}

/// The certificate names a run admits, by role.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Members {
    /// The launcher's certificate name (`None`: no launcher joins, as in a benchmark).
    pub launcher: Option<String>,
    /// The remote hosts.
    pub hosts: Vec<HostMember>,
}

/// What a peer may do on some keys, in one direction (`ingress`: from the peer to the router;
/// `egress`: from the router to the peer).
fn rule(id: String, flow: &str, messages: &[&str], key_exprs: Vec<String>) -> serde_json::Value {
    serde_json::json!({
        "id": id,
        "messages": messages,
        "flows": [flow],
        "permission": "allow",
        "key_exprs": key_exprs,
    })
}

/// zenoh's `access_control` section for `members` of the run with `keys`.
pub fn access_control(keys: &Keys, members: &Members) -> serde_json::Value {
    // Every member learns of the others' declarations (the learner's subscriber on every
    // actor's transitions, say, so that a publisher knows it is heard): they grant nothing.
    let mut rules = vec![rule(
        "declarations-seen".into(),
        "egress",
        &["declare_subscriber", "declare_queryable", "liveliness_token", "declare_liveliness_subscriber"],
        vec![keys.everything(), Keys::hello().to_owned()],
    )];
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    // The learner's own messages, heard by every member.
    let from_learner = || vec![keys.params(), keys.progress(), keys.control(), Keys::hello().to_owned()];
    if let Some(launcher) = &members.launcher {
        let hosts = || members.hosts.iter();
        let commands: Vec<String> = hosts().map(|h| keys.agent_commands(&h.host)).collect();
        let heard = vec![keys.all_heartbeats(), keys.all_agent_events(), keys.all_alive()];
        let sent: Vec<String> = std::iter::once(keys.control()).chain(commands.clone()).collect();
        rules.push(rule("launcher-sends".into(), "ingress", &["put"], sent.clone()));
        rules.push(rule(
            "launcher-listens".into(),
            "ingress",
            &["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            heard.clone(),
        ));
        rules.push(rule(
            "launcher-hears".into(),
            "egress",
            &["put", "liveliness_token", "declare_liveliness_subscriber", "reply"],
            heard,
        ));
        subjects.push(serde_json::json!({ "id": "launcher", "cert_common_names": [launcher] }));
        policies.push(serde_json::json!({
            "rules": ["launcher-sends", "launcher-listens", "launcher-hears", "declarations-seen"],
            "subjects": ["launcher"],
        }));
    }
    for (i, host) in members.hosts.iter().enumerate() {
        let actors = || host.actors.iter();
        let mut sent: Vec<String> = actors().map(|&a| keys.transitions(a)).collect();
        sent.extend(actors().map(|&a| keys.heartbeat(&format!("actor/{a}"))));
        sent.push(keys.heartbeat(&format!("agent/{}", host.host)));
        sent.push(keys.agent_events(&host.host));
        let mut tokens: Vec<String> = actors().map(|&a| keys.alive(&format!("actor/{a}/*"))).collect();
        tokens.push(keys.alive(&format!("agent/{}", host.host)));
        let mut heard = from_learner();
        heard.extend(actors().map(|&a| keys.acks(a)));
        heard.push(keys.agent_commands(&host.host));
        let asked = vec![keys.params(), Keys::hello().to_owned()];
        let id = |what: &str| format!("host{i}-{what}");
        rules.push(rule(id("sends"), "ingress", &["put"], sent.clone()));
        rules.push(rule(id("lives"), "ingress", &["liveliness_token"], tokens));
        rules.push(rule(id("listens"), "ingress", &["declare_subscriber"], heard.clone()));
        rules.push(rule(id("asks"), "ingress", &["query"], asked.clone()));
        rules.push(rule(id("hears"), "egress", &["put"], heard));
        rules.push(rule(id("answered"), "egress", &["reply"], asked));
        subjects.push(serde_json::json!({ "id": id("certificate"), "cert_common_names": [host.certificate] }));
        let mut names: Vec<String> =
            ["sends", "lives", "listens", "asks", "hears", "answered"].iter().map(|w| id(w)).collect();
        names.push("declarations-seen".to_owned());
        policies.push(serde_json::json!({ "rules": names, "subjects": [id("certificate")] }));
    }
    serde_json::json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::RunId;

    fn members() -> Members {
        Members {
            launcher: Some("anf-launcher".into()),
            hosts: vec![
                HostMember { host: "b".into(), certificate: "anf-agent-b".into(), actors: vec![1, 2] },
                HostMember { host: "c".into(), certificate: "anf-agent-c".into(), actors: vec![3] },
            ],
        }
    }

    /// The keys `subject` may use with `message` in `flow`, by the policies of `acl`.
    fn allowed(acl: &serde_json::Value, subject: &str, flow: &str, message: &str) -> Vec<String> {
        let rules: Vec<&serde_json::Value> = acl["policies"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|p| p["subjects"].as_array().unwrap().iter().any(|s| s == subject))
            .flat_map(|p| p["rules"].as_array().unwrap().iter())
            .map(|id| acl["rules"].as_array().unwrap().iter().find(|r| &r["id"] == id).unwrap())
            .collect();
        let mut keys: Vec<String> = rules
            .iter()
            .filter(|r| r["flows"].as_array().unwrap().iter().any(|f| f == flow))
            .filter(|r| r["messages"].as_array().unwrap().iter().any(|m| m == message))
            .flat_map(|r| r["key_exprs"].as_array().unwrap().iter().map(|k| k.as_str().unwrap().to_owned()))
            .collect();
        keys.sort();
        keys
    }

    #[test]
    fn each_role_sends_only_its_own_messages() {
        let keys = Keys::new(&RunId::new("r1").unwrap());
        let acl = access_control(&keys, &members());
        assert_eq!(acl["default_permission"], "deny");
        assert_eq!(
            allowed(&acl, "launcher", "ingress", "put"),
            ["anf/r1/agent/b/commands", "anf/r1/agent/c/commands", "anf/r1/control"]
        );
        assert_eq!(
            allowed(&acl, "host0-certificate", "ingress", "put"),
            [
                "anf/r1/agent/b/events",
                "anf/r1/heartbeat/actor/1",
                "anf/r1/heartbeat/actor/2",
                "anf/r1/heartbeat/agent/b",
                "anf/r1/transitions/1",
                "anf/r1/transitions/2",
            ]
        );
        assert_eq!(
            allowed(&acl, "host1-certificate", "ingress", "liveliness_token"),
            ["anf/r1/alive/actor/3/*", "anf/r1/alive/agent/c"]
        );
        // Nobody but the router itself answers queries or serves the hello.
        for subject in ["launcher", "host0-certificate", "host1-certificate"] {
            for message in ["reply", "declare_queryable", "delete"] {
                assert_eq!(allowed(&acl, subject, "ingress", message), Vec::<String>::new(), "{subject} {message}");
            }
        }
        // A host hears its own acks and commands, not another's.
        let heard = allowed(&acl, "host1-certificate", "egress", "put");
        assert!(heard.contains(&"anf/r1/acks/3".to_owned()) && heard.contains(&"anf/r1/agent/c/commands".to_owned()));
        assert!(!heard.iter().any(|k| k.ends_with("acks/1") || k.contains("agent/b")), "{heard:?}");
        assert_eq!(allowed(&acl, "host1-certificate", "ingress", "query"), ["anf/hello", "anf/r1/params"]);
    }
}
