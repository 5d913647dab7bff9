//! Every zenoh key the drivers use, built in one place.
//!
//! zenoh-bridge-ros2dds routes ROS 2 topic `/a/b` as key `a/b`; its `namespace` option is
//! prepended to every routed name, absolute ones included (`/cmd_vel` with namespace
//! `/bot1` is `bot1/cmd_vel`). The project's own compact stream lives under `symoflow/`,
//! with the same namespace, so ROS tools behind a bridge never see payloads they cannot
//! parse.

/// Topic the group publishes commands on (what Isaac Sim's ROS 2 bridge also listens to).
pub const DEFAULT_COMMAND_TOPIC: &str = "/joint_command";
/// Topic the robot (or the sidecar) publishes its measured state on.
pub const DEFAULT_FEEDBACK_TOPIC: &str = "/joint_states";
/// First chunk of the compact-encoding keys.
pub const COMPACT_PREFIX: &str = "symoflow";

/// A namespace or topic that is not a plain ROS 2 name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{name}` is not a usable ROS 2 name: {reason}")]
pub struct KeyError {
    pub name: String,
    pub reason: &'static str,
}

/// The chunks of a ROS 2 name (`/a/b`, `a/b`, `/` and `` for the root namespace).
fn ros_chunks<'a>(name: &'a str, what: &'static str) -> Result<Vec<&'a str>, KeyError> {
    let err = |reason| KeyError {
        name: name.to_owned(),
        reason,
    };
    let body = name.strip_prefix('/').unwrap_or(name);
    let body = if what == "namespace" {
        body.strip_suffix('/').unwrap_or(body)
    } else {
        body
    };
    if body.is_empty() {
        return if what == "namespace" {
            Ok(Vec::new())
        } else {
            Err(err("a topic needs at least one token"))
        };
    }
    let chunks: Vec<&str> = body.split('/').collect();
    for c in &chunks {
        if c.is_empty() {
            return Err(err("empty token (`//` or a trailing `/`)"));
        }
        if !c.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_') {
            return Err(err(
                "tokens hold only letters, digits and `_` (no `~`, `{}` substitutions)",
            ));
        }
        if c.as_bytes()[0].is_ascii_digit() {
            return Err(err("a token may not start with a digit"));
        }
    }
    Ok(chunks)
}

/// The key zenoh-bridge-ros2dds uses for ROS 2 `topic` when run with `namespace` (`/` or
/// empty for none).
pub fn ros2dds_key(namespace: &str, topic: &str) -> Result<String, KeyError> {
    let mut chunks = ros_chunks(namespace, "namespace")?;
    chunks.extend(ros_chunks(topic, "topic")?);
    Ok(chunks.join("/"))
}

/// The key of the compact stream for `topic` in `namespace`: `symoflow/<ns>/<topic>`.
pub fn compact_key(namespace: &str, topic: &str) -> Result<String, KeyError> {
    let mut chunks = vec![COMPACT_PREFIX];
    chunks.extend(ros_chunks(namespace, "namespace")?);
    chunks.extend(ros_chunks(topic, "topic")?);
    Ok(chunks.join("/"))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn maps_topics_like_the_bridge() {
        assert_eq!(ros2dds_key("/", "/joint_states").unwrap(), "joint_states");
        assert_eq!(ros2dds_key("", "/a/b").unwrap(), "a/b");
        assert_eq!(ros2dds_key("/bot1", "/cmd_vel").unwrap(), "bot1/cmd_vel");
        assert_eq!(ros2dds_key("bot1/", "cmd_vel").unwrap(), "bot1/cmd_vel");
        assert_eq!(
            ros2dds_key("/fleet/op3_a", DEFAULT_COMMAND_TOPIC).unwrap(),
            "fleet/op3_a/joint_command"
        );
        assert_eq!(
            compact_key("/op3", DEFAULT_FEEDBACK_TOPIC).unwrap(),
            "symoflow/op3/joint_states"
        );
        assert_eq!(compact_key("/", "/x").unwrap(), "symoflow/x");
    }

    #[test]
    fn refuses_names_that_are_not_plain_ros_names() {
        for (ns, topic) in [
            ("/", "/"),
            ("/", ""),
            ("/", "/a//b"),
            ("/", "/a/"),
            ("/", "~/private"),
            ("/", "/{node}/x"),
            ("/", "/1abc"),
            ("/a b", "/x"),
            ("/", "/a/*"),
        ] {
            assert!(ros2dds_key(ns, topic).is_err(), "{ns:?} {topic:?}");
        }
    }
}
