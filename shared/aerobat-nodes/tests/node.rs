//! The Node trait against the declared dataflow: a node takes exactly the topics its
//! service is declared to read, and a saved state restores to the same behaviour.

use aerobat_messages::*;
use aerobat_nodes::bridge::BridgeNode;
use aerobat_nodes::controller::ControllerNode;
use aerobat_nodes::dataflow::{Lifetime, DATAFLOW, REPLAY};
use aerobat_nodes::estimator::EstimatorNode;
use aerobat_nodes::lockstep::Lockstep;
use aerobat_nodes::planner::PlannerNode;
use aerobat_nodes::sim::SimNode;
use aerobat_nodes::{LoadedStack, Node, StackConfig};
use std::path::Path;

fn stack() -> LoadedStack {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    StackConfig::load(root.join("config/stack.toml")).unwrap()
}

/// Feeds an all-zero message of every topic; (topic, refused as unread).
fn refusals<N: Node>(stack: &LoadedStack) -> Vec<(&'static str, bool)> {
    TOPICS
        .iter()
        .map(|t| {
            let mut node = N::from_stack(stack).unwrap();
            let zero = vec![0u8; t.size];
            let r = with_message(t.service, &zero, |m| node.on_message(m, &mut |_| {})).unwrap();
            let unread = r.is_err_and(|e| e.to_string().contains("does not read"));
            (t.service, unread)
        })
        .collect()
}

fn check<N: Node>(stack: &LoadedStack) {
    let ports = DATAFLOW.iter().find(|p| p.service == N::SERVICE).unwrap();
    for (topic, unread) in refusals::<N>(stack) {
        let declared = ports.reads.iter().find(|p| p.topic.service == topic);
        let replayed = declared.is_some_and(|p| p.open_while_running_under(REPLAY));
        match declared {
            None => assert!(
                unread,
                "{}: takes `{topic}`, which its service never reads",
                N::SERVICE
            ),
            Some(_) if replayed => assert!(!unread, "{}: refuses `{topic}`, declared read", N::SERVICE),
            // read under another config, or by the shell at start: either way
            Some(p) => assert!(p.lifetime == Lifetime::Start || !p.only_if.is_empty()),
        }
    }
}

#[test]
fn every_node_takes_the_topics_its_service_reads_and_refuses_the_others() {
    // GIVEN the shipped stack config
    let stack = stack();
    // WHEN every node is handed a message of every topic
    // THEN the topics it refuses as unread are exactly those its service is not
    // declared to read (in the replayed config)
    check::<SimNode>(&stack);
    check::<EstimatorNode>(&stack);
    check::<PlannerNode>(&stack);
    check::<ControllerNode>(&stack);
    check::<BridgeNode>(&stack);
}

#[test]
fn a_node_restored_from_its_state_answers_like_the_node_it_was_saved_from() {
    // GIVEN the start-mission flight of the shipped config, flown 1.5 s in lock-step
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut cfg = stack().config;
    cfg.resolve_paths(&root.join("config"));
    let stack = cfg.load_referenced(Path::new("test")).unwrap();
    let mut run = Lockstep::new(&stack).unwrap();
    for _ in 0..1500 {
        assert!(run.step(|_| {}).is_empty());
    }
    // WHEN fresh nodes restore the flown nodes' states (through the trait, as JSON)
    fn copy<N: Node>(stack: &LoadedStack, from: &N) -> N {
        let json = serde_json::to_string(&from.state()).unwrap();
        let mut n = N::from_stack(stack).unwrap();
        n.restore(&serde_json::from_str(&json).unwrap()).unwrap();
        n
    }
    let mut est = copy(&stack, &run.estimator);
    let mut ctl = copy(&stack, &run.controller);
    let mut br = copy(&stack, &run.bridge);
    // THEN for the next 500 steps each copy answers the runner's inputs with the
    // runner's outputs, bit for bit
    for _ in 0..500 {
        let mut seen: Vec<(&'static str, Vec<u8>)> = Vec::new();
        run.step(|m| seen.push((m.topic().service, m.bytes().to_vec())));
        let mut mine: Vec<(&'static str, Vec<u8>)> = Vec::new();
        for (t, b) in &seen {
            with_message(t, b, |m| {
                let mut keep = |o: Message<'_>| mine.push((o.topic().service, o.bytes().to_vec()));
                if m.is_on(Imu::TOPIC) || m.is_on(MocapPose::TOPIC) {
                    est.on_message(m, &mut keep).unwrap();
                }
                if m.is_on(StateEstimate::TOPIC) {
                    // the protocol: the controller's command reaches the bridge first
                    let mut cmd = None;
                    ctl.on_message(m, &mut |a| {
                        keep(a);
                        cmd = <&AttitudeCommand>::try_from(a).ok().copied();
                    })
                    .unwrap();
                    if let Some(a) = &cmd {
                        br.on_message(a.into(), &mut keep).unwrap();
                    }
                    br.on_message(m, &mut keep).unwrap();
                }
            });
        }
        let derived: Vec<_> = seen
            .iter()
            .filter(|(t, _)| {
                [StateEstimate::TOPIC, AttitudeCommand::TOPIC, MotorCommand::TOPIC]
                    .iter()
                    .any(|x| x.service == *t)
            })
            .cloned()
            .collect();
        let mut sorted_mine = mine.clone();
        let mut sorted_seen = derived.clone();
        sorted_mine.sort();
        sorted_seen.sort();
        assert_eq!(sorted_mine, sorted_seen);
    }
}
