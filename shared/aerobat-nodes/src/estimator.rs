//! The estimator node: the error-state Kalman filter of `aerobat-estimator` fed with IMU
//! and motion-capture messages, one state estimate per IMU sample.
//!
//! * **Motion capture** ([`EstimatorNode::on_mocap`]): a frame is stamped with the time it
//!   was *taken* (`measured_ns`); the filter rewinds to that time, fuses it and
//!   re-propagates its stored IMU samples (latency compensation inside
//!   `aerobat_estimator::Estimator`). A frame taken after the newest IMU sample (zero
//!   latency, or a frame before the first IMU sample) cannot be fused yet: it waits in a
//!   small fixed queue ([`MOCAP_QUEUE_LEN`]) until an IMU sample reaches its time.
//! * **IMU** ([`EstimatorNode::on_imu`]): the prediction over `dt` from the stamps (the
//!   first sample nominal [`NOMINAL_DT_S`], gaps clamped to [`ImuSource::max_dt_s`]), then the queued
//!   frames now due; one [`StateEstimate`] stamped with the IMU stamp.
//! * **Divergence**: the estimate says `ESTIMATE_DIVERGED` (the bridge's estimate
//!   failsafe takes over); with [`EstimatorConfig::reset_on_divergence`] the filter is
//!   then reset and re-initialises from the next frame (`ESTIMATE_UNINITIALISED` until
//!   then). A non-finite filter state is never published: the message then carries zeros
//!   with an identity attitude.
//!
//! No allocation per message (the filter's history and the frame queue are allocated in
//! [`EstimatorNode::new`]).

use crate::NodeError;
use aerobat_convert::prelude::*;
use aerobat_estimator::{Estimator, EstimatorParams, EstimatorState, Status};
use aerobat_messages::{
    ns_to_s, Header, Imu, MocapPose, StateEstimate, ESTIMATE_DIVERGED, ESTIMATE_UNINITIALISED,
};
use aerobat_sensors::{ImuParams, MocapParams, MocapSample};
use serde::{Deserialize, Serialize};

/// `[estimator.noise]`: the sensors the filter's noise model is matched to
/// (`EstimatorParams::matched`). On a real vehicle: the datasheet values of its IMU and
/// motion-capture system; in a simulated flight, those of `[sim.imu]` and `[sim.mocap]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NoiseModel {
    /// `[estimator.noise.imu]`: noise densities, bias random walks, turn-on biases and
    /// vibration (default: vehicle.md's conservative end, as `[sim.imu]`). `rate_hz`,
    /// Hz, is the rate the vibration is sampled at (it turns `gyro_vibration_rms` into a
    /// noise density); the filter itself integrates over the message stamps.
    pub imu: ImuParams,
    /// `[estimator.noise.mocap]`: position and attitude noise (default: vehicle.md's
    /// conservative end, as `[sim.mocap]`). `rate_hz` and `latency` are not used: each
    /// frame carries the time it was taken.
    pub mocap: MocapParams,
}

impl Default for NoiseModel {
    fn default() -> Self {
        Self {
            imu: ImuParams::conservative(),
            mocap: MocapParams::conservative(),
        }
    }
}

/// `[estimator] imu_source`: where the IMU samples the filter integrates come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ImuSource {
    /// `aerobat/imu` (default): the simulator's IMU, or an IMU driver's on a vehicle.
    #[default]
    Sensor,
    /// The autopilot's own IMU, as the attitude-level bridge publishes it on
    /// `aerobat/autopilot/state` (each sample once, `AP_VALID_IMU_NEW`, stamped on the
    /// stack's clock at receipt): what a vehicle whose only IMU is the flight
    /// controller's flies on. Its rate is the link's (Betaflight's MSP: up to 100 Hz).
    Autopilot,
}

/// `[estimator]` of `config/stack.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorConfig {
    /// Filter parameters, every one given. None (the default): matched to
    /// [`EstimatorConfig::noise`].
    pub filter: Option<EstimatorParams>,
    /// The sensor noise the filter is matched to, when [`EstimatorConfig::filter`] is not
    /// given. Absent from a stack config file (all files written before this section
    /// existed): `StackConfig::parse` fills in the sensor models of `[sim]`, which is
    /// what those files meant. None here (a config built in code): [`NoiseModel`]'s
    /// default, which is also `[sim]`'s.
    pub noise: Option<NoiseModel>,
    /// After an estimate that says diverged, forget the initialisation so that the next
    /// motion-capture frame re-initialises the filter (default true). False: stay
    /// diverged until the service restarts.
    pub reset_on_divergence: bool,
    /// Where the IMU samples come from (default `"sensor"`, `aerobat/imu`).
    pub imu_source: ImuSource,
    /// The outlier gate on the motion-capture innovation (squared Mahalanobis
    /// distance), when the filter is matched to [`EstimatorConfig::noise`]; None: the
    /// filter's default (the 99.99 % point of chi-square with 6 degrees of freedom).
    /// A wide gate trusts motion capture over an IMU that misses impacts: a polled
    /// autopilot IMU at 50-100 Hz aliases a touchdown's 1 ms gyro impulse into a jump
    /// of several degrees, which the default gate then refuses the frames to correct.
    pub gate_chi2: Option<f64>,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            filter: None,
            noise: None,
            reset_on_divergence: true,
            imu_source: ImuSource::Sensor,
            gate_chi2: None,
        }
    }
}

impl EstimatorConfig {
    /// Checks the filter parameters and the noise model; the error names the dotted
    /// field.
    pub fn validate(&self) -> Result<(), (String, String)> {
        if let Some(n) = &self.noise {
            n.imu
                .validate()
                .map_err(|e| (format!("estimator.noise.{}", e.field), e.reason.clone()))?;
            n.mocap
                .validate()
                .map_err(|e| (format!("estimator.noise.{}", e.field), e.reason.clone()))?;
        }
        if self.gate_chi2.is_some() && self.filter.is_some() {
            return Err((
                "estimator.gate_chi2".into(),
                "applies to the matched filter only: with [estimator.filter], set its gate_chi2".into(),
            ));
        }
        self.params().validate().map_err(|e| match e {
            // matched: the field the file can hold (`estimator.gate_chi2`)
            aerobat_estimator::EstimatorError::InvalidParam { field, reason } if self.filter.is_none() => {
                (field, reason)
            }
            e => ("estimator.filter".to_string(), e.to_string()),
        })
    }

    /// The filter parameters in effect: [`EstimatorConfig::filter`], or matched to
    /// [`EstimatorConfig::noise`].
    pub fn params(&self) -> EstimatorParams {
        self.filter.clone().unwrap_or_else(|| {
            let n = self.noise.clone().unwrap_or_default();
            let mut p = EstimatorParams::matched(&n.imu, &n.mocap);
            if let Some(g) = self.gate_chi2 {
                p.gate_chi2 = g;
            }
            p
        })
    }
}

/// Motion-capture frames that can wait for the IMU to reach their time, count.
pub const MOCAP_QUEUE_LEN: usize = 8;
/// Integration interval of the first IMU sample, s (1 kHz).
pub const NOMINAL_DT_S: f64 = 1e-3;
/// Longest integration interval of `aerobat/imu` (a 1 kHz sensor), s: a longer gap
/// between two IMU stamps is integrated as this (the IMU stopped; the covariance then
/// grows by no more than this step).
pub const MAX_DT_S: f64 = 0.05;
/// Longest integration interval of the autopilot's IMU, s: a polled link (MSP) leaves
/// gaps of 50-120 ms (observed with Betaflight SITL) that are motion all the same, so
/// clamping them at [`MAX_DT_S`] would drop time from the prediction.
pub const MAX_AUTOPILOT_DT_S: f64 = 0.25;

impl ImuSource {
    /// The longest interval one sample is integrated over, s.
    pub fn max_dt_s(self) -> f64 {
        match self {
            ImuSource::Sensor => MAX_DT_S,
            ImuSource::Autopilot => MAX_AUTOPILOT_DT_S,
        }
    }
}

/// A motion-capture frame waiting for the IMU to reach its time.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct QueuedFrame {
    /// When the frame was taken, ns.
    pub measured_ns: u64,
    /// When it was delivered (its header stamp), ns: it is fused at the first IMU sample
    /// stamped at or after this, whenever the message itself arrived (in lock-step the
    /// sim may run a step or two ahead of the estimator), so the result never depends on
    /// the scheduling.
    #[serde(default)]
    pub delivered_ns: u64,
    /// The frame (`t` = `measured_ns` in s).
    pub sample: MocapSample,
}

/// Counters of the node (also in its saved state).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct EstimatorStats {
    /// IMU samples predicted, count.
    pub imu: u64,
    /// IMU samples refused (invalid, stamp not after the previous one), count.
    pub imu_refused: u64,
    /// Motion-capture frames handed to the filter (fused, initialising, or gated out:
    /// see the filter's own counts in the estimate), count.
    pub mocap: u64,
    /// Motion-capture frames refused (invalid, out of order, older than the history,
    /// queue full), count; includes queued frames the filter refused once due.
    pub mocap_refused: u64,
    /// Filter resets after a divergence, count.
    pub resets: u64,
}

/// Everything the node remembers, for [`EstimatorNode::restore`] (serde).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EstimatorNodeState {
    /// The filter's state.
    pub filter: EstimatorState,
    /// Stamp of the newest accepted IMU sample, ns.
    pub last_imu_ns: Option<u64>,
    /// Sequence number of the next estimate.
    pub seq: u64,
    /// Frames waiting for the IMU, oldest first (at most [`MOCAP_QUEUE_LEN`]).
    pub queue: Vec<QueuedFrame>,
    /// Counters.
    pub stats: EstimatorStats,
}

/// The estimator as a pure state machine (see the module docs).
#[derive(Clone, Debug)]
pub struct EstimatorNode {
    filter: Estimator,
    reset_on_divergence: bool,
    imu_source: ImuSource,
    last_imu_ns: Option<u64>,
    seq: u64,
    queue: [Option<QueuedFrame>; MOCAP_QUEUE_LEN],
    queued: usize,
    stats: EstimatorStats,
}

impl EstimatorNode {
    /// A node with the filter parameters of `cfg` (`[estimator]` alone: its own
    /// `filter` or `noise`); refuses invalid parameters naming the field.
    pub fn new(cfg: &EstimatorConfig) -> Result<Self, NodeError> {
        cfg.validate()
            .map_err(|(field, reason)| NodeError::config(field, reason))?;
        let filter = Estimator::new(cfg.params()).map_err(|e| match e {
            aerobat_estimator::EstimatorError::InvalidParam { field, reason } => {
                NodeError::config(field, reason)
            }
            other => NodeError::config("estimator.filter", other.to_string()),
        })?;
        Ok(Self {
            filter,
            reset_on_divergence: cfg.reset_on_divergence,
            imu_source: cfg.imu_source,
            last_imu_ns: None,
            seq: 0,
            queue: [None; MOCAP_QUEUE_LEN],
            queued: 0,
            stats: EstimatorStats::default(),
        })
    }

    /// Where it takes its IMU samples from.
    pub fn imu_source(&self) -> ImuSource {
        self.imu_source
    }

    /// The filter (read only: its health, covariance, parameters).
    pub fn filter(&self) -> &Estimator {
        &self.filter
    }

    /// The counters.
    pub fn stats(&self) -> EstimatorStats {
        self.stats
    }

    /// Frames waiting for the IMU to reach their time, count.
    pub fn queued(&self) -> usize {
        self.queued
    }

    /// One motion-capture frame. Refused (the node keeps its state) when `validate()`
    /// fails, or when the filter refuses it (out of order, older than the IMU history);
    /// a frame taken after the newest IMU sample waits in the queue (refused when the
    /// queue is full).
    pub fn on_mocap(&mut self, m: &MocapPose) -> Result<(), NodeError> {
        let r = self.mocap(m);
        if r.is_err() {
            self.stats.mocap_refused += 1;
        }
        r
    }

    fn mocap(&mut self, m: &MocapPose) -> Result<(), NodeError> {
        m.validate()?;
        let due = self
            .last_imu_ns
            .is_some_and(|t| m.measured_ns <= t && m.header.stamp_ns <= t);
        if !due || self.queued > 0 {
            // wait for the IMU (behind any frame already waiting: keep the order)
            if let Some(newest) = self.queue_newest() {
                if m.measured_ns <= newest {
                    return Err(NodeError::Input(format!(
                        "MocapPose: `measured_ns` {} is not after the frame waiting for the IMU ({newest})",
                        m.measured_ns
                    )));
                }
            }
            if self.queued == MOCAP_QUEUE_LEN {
                return Err(NodeError::Input(format!(
                    "MocapPose: {MOCAP_QUEUE_LEN} frames already wait for the IMU to reach their time; frame taken at {} ns dropped",
                    m.measured_ns
                )));
            }
            self.queue[self.queued] = Some(QueuedFrame {
                measured_ns: m.measured_ns,
                delivered_ns: m.header.stamp_ns,
                sample: m.to_sample(),
            });
            self.queued += 1;
            if due {
                self.apply_due();
            }
            return Ok(());
        }
        self.fuse(&m.to_sample())
    }

    fn queue_newest(&self) -> Option<u64> {
        self.queued
            .checked_sub(1)
            .and_then(|i| self.queue[i])
            .map(|f| f.measured_ns)
    }

    fn fuse(&mut self, s: &MocapSample) -> Result<(), NodeError> {
        self.filter
            .update_mocap(s)
            .map_err(|e| NodeError::Input(format!("MocapPose: {e}")))?;
        self.stats.mocap += 1;
        Ok(())
    }

    /// Hands the queued frames taken by the newest IMU stamp to the filter, in order.
    fn apply_due(&mut self) {
        let Some(now) = self.last_imu_ns else { return };
        let mut taken = 0;
        while taken < self.queued {
            let Some(f) = self.queue[taken] else { break };
            if f.measured_ns > now || f.delivered_ns > now {
                break;
            }
            if self.fuse(&f.sample).is_err() {
                self.stats.mocap_refused += 1;
            }
            taken += 1;
        }
        if taken > 0 {
            self.queue.copy_within(taken..self.queued, 0);
            for slot in &mut self.queue[self.queued - taken..self.queued] {
                *slot = None;
            }
            self.queued -= taken;
        }
    }

    /// One IMU sample: the prediction to its stamp (dt from the stamps: the first sample
    /// [`NOMINAL_DT_S`], gaps clamped to [`ImuSource::max_dt_s`]), then the queued frames now due.
    /// Returns one estimate stamped with the IMU stamp and the node's next sequence
    /// number: status `ESTIMATE_UNINITIALISED` with zeros and an identity attitude until
    /// the first frame initialises the filter. Refused (the node keeps its state, no
    /// estimate) when `validate()` fails or the stamp is not after the previous one.
    pub fn on_imu(&mut self, imu: &Imu) -> Result<StateEstimate, NodeError> {
        let r = self.imu(imu);
        if r.is_err() {
            self.stats.imu_refused += 1;
        }
        r
    }

    fn imu(&mut self, imu: &Imu) -> Result<StateEstimate, NodeError> {
        imu.validate()?;
        let now = imu.header.stamp_ns;
        let dt = match self.last_imu_ns {
            None => NOMINAL_DT_S,
            Some(prev) if now <= prev => {
                return Err(NodeError::Input(format!(
                    "Imu: stamp {now} ns is not after the previous sample ({prev} ns)"
                )))
            }
            Some(prev) => ns_to_s(now - prev).min(self.imu_source.max_dt_s()),
        };
        self.filter
            .predict(&imu.to_sample(), dt)
            .map_err(|e| NodeError::Input(format!("Imu: {e}")))?;
        self.last_imu_ns = Some(now);
        self.stats.imu += 1;
        self.apply_due();
        let header = Header::new(now, self.seq);
        self.seq += 1;
        let msg = self.message(header);
        if msg.status == ESTIMATE_DIVERGED && self.reset_on_divergence {
            self.filter.reset();
            self.stats.resets += 1;
        }
        Ok(msg)
    }

    /// The filter's estimate as a message, never with NaN.
    fn message(&self, header: Header) -> StateEstimate {
        let h = self.filter.health();
        let blank = |status: u8| StateEstimate {
            header,
            q: [1.0, 0.0, 0.0, 0.0],
            time_since_mocap: h.time_since_mocap.unwrap_or(-1.0),
            fused: h.fused,
            rejected: h.rejected,
            consecutive_rejected: h.consecutive_rejected,
            status,
            ..StateEstimate::default()
        };
        match self.filter.estimate() {
            None => blank(ESTIMATE_UNINITIALISED),
            Some(e) => {
                let msg = StateEstimate::from_estimate(header, &e, &h);
                if msg.validate().is_ok() {
                    msg
                } else {
                    let mut b = blank(ESTIMATE_DIVERGED);
                    if !(b.time_since_mocap >= 0.0 && b.time_since_mocap.is_finite()) {
                        b.time_since_mocap = -1.0;
                    }
                    b
                }
            }
        }
    }

    /// The filter status now.
    pub fn status(&self) -> Status {
        self.filter.health().status
    }

    /// A snapshot of everything the node remembers (allocates).
    pub fn state(&self) -> EstimatorNodeState {
        EstimatorNodeState {
            filter: self.filter.state(),
            last_imu_ns: self.last_imu_ns,
            seq: self.seq,
            queue: self.queue[..self.queued].iter().flatten().copied().collect(),
            stats: self.stats,
        }
    }

    /// Continues from a snapshot of [`EstimatorNode::state`] (of a node with the same
    /// parameters): the next outputs are bit for bit those the original node would have
    /// given. Refused, leaving the node untouched, when the filter refuses its part, the
    /// queue is longer than [`MOCAP_QUEUE_LEN`], not in time order or not finite.
    pub fn restore(&mut self, s: &EstimatorNodeState) -> Result<(), NodeError> {
        let bad = |why: String| Err(NodeError::Input(format!("estimator state: {why}")));
        if s.queue.len() > MOCAP_QUEUE_LEN {
            return bad(format!(
                "{} queued frames, at most {MOCAP_QUEUE_LEN}",
                s.queue.len()
            ));
        }
        for (i, f) in s.queue.iter().enumerate() {
            if !f.sample.is_finite() {
                return bad(format!("queued frame {i} is not finite"));
            }
            if i > 0 && f.measured_ns <= s.queue[i - 1].measured_ns {
                return bad(format!("queued frame {i} is not after frame {}", i - 1));
            }
        }
        self.filter
            .restore(&s.filter)
            .map_err(|e| NodeError::Input(e.to_string()))?;
        self.last_imu_ns = s.last_imu_ns;
        self.seq = s.seq;
        self.queue = [None; MOCAP_QUEUE_LEN];
        for (slot, f) in self.queue.iter_mut().zip(&s.queue) {
            *slot = Some(*f);
        }
        self.queued = s.queue.len();
        self.stats = s.stats;
        Ok(())
    }
}

/// Serialises as [`EstimatorNodeState`] (same fields, same order), borrowing the node.
#[derive(Serialize)]
#[serde(bound = "")]
struct EstimatorView<'a, F: Serialize, Q: Iterator<Item = &'a QueuedFrame> + Clone> {
    filter: F,
    last_imu_ns: Option<u64>,
    seq: u64,
    queue: crate::checkpoint::SeqView<Q>,
    stats: EstimatorStats,
}

impl crate::Checkpointed for EstimatorNode {
    fn checkpoint(&self) -> impl Serialize + '_ {
        EstimatorView {
            filter: self.filter.state_view(),
            last_imu_ns: self.last_imu_ns,
            seq: self.seq,
            queue: crate::checkpoint::SeqView(self.queue[..self.queued].iter().flatten()),
            stats: self.stats,
        }
    }

    fn resume(&mut self, state: EstimatorNodeState) -> Result<(), NodeError> {
        self.restore(&state)
    }
}
