//! The estimator service: IMU (1 kHz) and motion capture (100 Hz) in, one state estimate
//! per IMU sample out (`aerobat_nodes::estimator::EstimatorNode`, step 2 of the step
//! protocol in `aerobat_nodes`). The IMU is `aerobat/imu`, or with
//! `estimator.imu_source = "autopilot"` the autopilot's, each new sample of
//! `aerobat/autopilot/state` (the same loop: one estimate per sample).
//!
//! On each IMU wake-up it takes every queued IMU sample, each after draining the
//! motion-capture frames received by then (the sim publishes a step's frame before its
//! IMU sample), publishing one estimate each; the first estimate of each outer-loop
//! period also notifies [`aerobat_messages::ESTIMATE_PERIOD_EVENT`], the controller's
//! wake-up.
//! Health: `HEALTH_STARTING` until the filter is initialised, `HEALTH_OK` while fusing,
//! `HEALTH_DEGRADED` while coasting, `HEALTH_ERROR` when diverged. Both clocks behave the
//! same (time comes from the IMU stamps).
use aerobat_bus::{BusError, EventLoop, Subscriber, Token, Wake};
use aerobat_messages::{
    AutopilotState, Imu, Message, MocapPose, StateEstimate, ESTIMATE_COASTING, ESTIMATE_DIVERGED,
    ESTIMATE_OK, HEALTH_DEGRADED, HEALTH_ERROR, HEALTH_OK, HEALTH_STARTING,
};
use aerobat_nodes::estimator::{EstimatorNode, ImuSource};
use aerobat_nodes::Node;
/// The node's checkpoint is saved with the first IMU sample of every such period of
/// stamps, ns: its IMU history makes it about 100 kB, and a restart catches up from it
/// through the samples since, which the sensor topics keep (256 ms of IMU, 160 ms of
/// motion capture), to exactly where a save every step would have put it.
const CHECKPOINT_PERIOD_NS: u64 = 10_000_000;

/// Period of the fallback drain (see `run`).
const FALLBACK: std::time::Duration = std::time::Duration::from_millis(20);

use aerobat_runtime::{Health, HotPath, RuntimeError, ServiceArgs};

/// Logs a refused or failed item on its 1st, 2nd, 4th, 8th... occurrence (no flood at
/// 1 kHz).
fn health_status(estimate_status: u8) -> u8 {
    match estimate_status {
        ESTIMATE_OK => HEALTH_OK,
        ESTIMATE_COASTING => HEALTH_DEGRADED,
        ESTIMATE_DIVERGED => HEALTH_ERROR,
        _ => HEALTH_STARTING,
    }
}

/// The IMU stream (`estimator.imu_source`): `aerobat/imu`, or the autopilot's state,
/// whose samples bring a new IMU sample or not (the node answers only the first).
enum ImuFeed {
    Sensor(Subscriber<Imu>),
    Autopilot(Subscriber<AutopilotState>),
}

/// One input of the IMU stream.
enum ImuInput {
    Sensor(Imu),
    Autopilot(AutopilotState),
}

impl ImuInput {
    fn message(&self) -> Message<'_> {
        match self {
            ImuInput::Sensor(m) => m.into(),
            ImuInput::Autopilot(m) => m.into(),
        }
    }
}

impl ImuFeed {
    fn open(bus: &aerobat_bus::Bus, source: ImuSource) -> Result<Self, BusError> {
        Ok(match source {
            ImuSource::Sensor => ImuFeed::Sensor(bus.subscriber()?),
            ImuSource::Autopilot => ImuFeed::Autopilot(bus.subscriber()?),
        })
    }

    fn attach<'a>(&'a self, lp: &mut EventLoop<'_, 'a>) -> Result<Token, BusError> {
        match self {
            ImuFeed::Sensor(s) => lp.on_message(s),
            ImuFeed::Autopilot(s) => lp.on_message(s),
        }
    }

    fn clear_events(&self) -> Result<u64, BusError> {
        match self {
            ImuFeed::Sensor(s) => s.clear_events(),
            ImuFeed::Autopilot(s) => s.clear_events(),
        }
    }

    fn receive(&self) -> Result<Option<ImuInput>, BusError> {
        Ok(match self {
            ImuFeed::Sensor(s) => s.receive()?.map(ImuInput::Sensor),
            ImuFeed::Autopilot(s) => s.receive()?.map(ImuInput::Autopilot),
        })
    }
}

fn publish(out: &aerobat_bus::Publisher<StateEstimate>, health: &mut Health, e: &StateEstimate) {
    match out.publish(e) {
        Ok(_) => health.published(),
        Err(err) => {
            health.error();
            aerobat_runtime::log_sparse(health.current().errors, "publishing the estimate failed", &err);
        }
    }
}

fn take_mocap(node: &mut EstimatorNode, health: &mut Health, m: &MocapPose, handled: &dyn Fn(u64) -> bool) {
    if handled(m.header.stamp_ns) {
        return;
    }
    match node.on_message(m.into(), &mut |_| {}) {
        Ok(_) => health.received(m.header.stamp_ns),
        Err(e) => {
            health.received_refused();
            aerobat_runtime::log_sparse(node.stats().mocap_refused, "motion-capture frame refused", &e);
        }
    }
}

/// Runs the service until SIGINT or SIGTERM (mid-flight with `AEROBAT_RESTORE`; a
/// restart resumes the node from its checkpoint, [`CHECKPOINT_PERIOD_NS`]).
pub fn run(args: &ServiceArgs) -> Result<(), RuntimeError> {
    let mut service = aerobat_runtime::start("estimator", args)?;
    let cfg = service.config().clone();
    let mut node = EstimatorNode::from_stack(&service.stack).map_err(|source| RuntimeError::Node {
        service: "estimator",
        source,
    })?;
    aerobat_runtime::restore_saved_state("estimator", |snap| {
        snap.estimator.as_ref().map(|st| node.restore(st))
    })?;
    // Resumed warm: the sensor topics' history hands this subscriber the recent samples,
    // those up to the checkpoint's stamp already handled by the process it replaces.
    let (mut warm, resumed) =
        aerobat_runtime::checkpoint::Warm::start("estimator", service.bus.prefix(), &mut node);
    let handled = |stamp: u64| resumed.is_some_and(|r| stamp <= r);
    let bus = &service.bus;
    let imu = ImuFeed::open(bus, cfg.estimator.imu_source)?;
    let mocap = bus.subscriber::<MocapPose>()?;
    // the controller wakes once per outer period (ESTIMATE_PERIOD_EVENT), not per estimate
    let outer_period_ns = cfg.controller.period_ms * 1_000_000;
    let out = bus.publisher::<StateEstimate>()?.with_period_event(
        bus,
        aerobat_messages::ESTIMATE_PERIOD_EVENT,
        outer_period_ns,
    )?;
    let waitset = bus.waitset()?;
    let mut lp = EventLoop::new(&waitset);
    let on_imu = imu.attach(&mut lp)?;
    // also a fallback: samples whose wake-up came late (or, rarely, never) are handled
    // within 20 ms anyway (results depend only on stamps, so this changes no output),
    // and the health heartbeat goes on while no sample comes
    lp.recheck_every(FALLBACK)?;
    service.ready();
    let health = &mut service.health;

    // One IMU sample at a time, each after draining the motion capture received by then:
    // the sim publishes a step's frame before its IMU sample, so once the sample is here
    // every frame delivered by its stamp is too (draining before receiving would miss a
    // frame published between the two: a race a loaded machine hits). Frames of later
    // steps wait in the node's queue for their delivery stamp, so the result does not
    // depend on how far ahead the sim runs.
    // Catching up after a warm restart (the samples missed while down, handed over by
    // the topic's history): only the newest estimate of the burst is published, so the
    // controller and the bridge never see the stamps go back.
    let mut catching_up = resumed.is_some();
    let mut saved = resumed.unwrap_or(0);
    let mut step = |health: &mut Health| -> Result<(), RuntimeError> {
        imu.clear_events()?;
        let mut held = None;
        loop {
            let Some(s) = imu.receive()? else {
                // frames without a sample yet (the first ones, or a sim holding): queued
                mocap.drain(|m| take_mocap(&mut node, health, m, &handled))?;
                break;
            };
            mocap.drain(|m| take_mocap(&mut node, health, m, &handled))?;
            let stamp = s.message().header().stamp_ns;
            if handled(stamp) {
                continue;
            }
            match aerobat_nodes::answer::<_, StateEstimate>(&mut node, s.message()) {
                Ok(Some(estimate)) => {
                    if stamp / CHECKPOINT_PERIOD_NS != saved / CHECKPOINT_PERIOD_NS {
                        warm.save(stamp, &node);
                        saved = stamp;
                    }
                    health.received(stamp);
                    health.set_status(health_status(estimate.status));
                    if catching_up {
                        held = Some(estimate);
                    } else {
                        publish(&out, health, &estimate);
                    }
                }
                Ok(None) => {}
                Err(e) => {
                    health.received_refused();
                    aerobat_runtime::log_sparse(node.stats().imu_refused, "IMU sample refused", &e);
                }
            }
        }
        if let Some(e) = held {
            tracing::info!(stamp_ns = e.header.stamp_ns, "caught up after the restart");
            publish(&out, health, &e);
            catching_up = false;
        }
        Ok(())
    };

    let mut hot = HotPath::one_khz("estimator");
    let result = aerobat_runtime::serve(
        &lp,
        health,
        |h| h,
        |health, wake| match wake {
            Wake::Message(t) if t == on_imu => hot.step(|| step(health)),
            _ => Ok(()),
        },
    );
    hot.report();
    tracing::info!(stats = ?node.stats(), "estimator stopped");
    result
}
