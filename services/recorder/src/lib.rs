//! The recorder service: every topic of `aerobat_messages::TOPICS` into one MCAP file
//! (`aerobat_recording::Recorder`, raw payload bytes as `ros2msg`/`cdr`).
//!
//! One subscriber per topic, drained every `recorder.drain_period_ms` (wall clock; the
//! 1 kHz topics buffer 8192 samples, 0.4 s of wall time at 20x real time). Each drain is merged
//! across topics and recorded in stamp order (log and publish time = `header.stamp_ns`;
//! a message stamped before one already written keeps the file's latest log time and is
//! counted; one stamped more than 1 s ahead of the stack's clock, a bad or foreign stamp,
//! is logged at the clock with a warning instead of being held back), then flushed per
//! `recorder.flush_interval_s` on the monotonic clock. The
//! health topic interleaves one publisher per service, so its MCAP sequence is the
//! recorder's own count in write order (the payload keeps each service's `seq`) and its gaps are
//! counted per service. Topics named in `recorder.keep_every` are thinned: every message
//! is received and counted for gaps, only those whose `seq` is a multiple of N are
//! written (the sidecar's `received` and `recorded` then differ by design).
//!
//! The file is `<stack.recordings>/<recorder.file>`, or `flight-<UTC>.mcap` when the name
//! is empty. On SIGINT/SIGTERM: one more drain, `finish()`, and a sidecar `<file>.json`
//! (per-topic counts, gaps, restarts, totals, path, finished or not). An unwritable path
//! or a full disk is logged at error level naming the path, health goes to ERROR, and
//! the recorder keeps draining (and dropping) so the flight goes on; it still exits 0
//! and the sidecar says what failed.
//!
//! Limits ([`parts`]): before a message that finds the current file at
//! `recorder.max_file_mb` (a bound of its finished size: `Recorder::size_bytes`) or its span
//! of log times at `recorder.max_file_s`, the file is finished with its sidecar and the
//! recording goes on in the next part, `<stem>.1.mcap`, `<stem>.2.mcap`... Every part
//! starts with the embedded records of [`embed`] and every schema and channel, so it
//! reads and replays alone; MCAP sequence numbers go on across parts (no message is lost
//! or written twice at a cut). Each sidecar adds `part` (0 for the first file), `ended`
//! (`max_file_mb`, `max_file_s`, `min_free_mb` or `stopped`) and `next` (the next part's
//! file name, null for the last). With `recorder.keep_files = N` only the newest N
//! parts (and sidecars) of this recording stay: older ones are deleted, logged at info.
//! `recorder.min_free_mb` is a free-space floor of the recordings folder (statvfs), read
//! when a part opens and then at most once a second of wall time: below it the oldest
//! finished parts are deleted first when `keep_files` is set (the newest data matter
//! most); if the space is still short, the file is finished (readable), nothing more is
//! written, the error names the folder, free space and floor, health goes to ERROR, the
//! sidecar's `error` says why, and the flight goes on.
//!
//! Beside the raw topics it writes the Foxglove view of the flight ([`view`]: transforms,
//! scene, attitude command in the SDK's protobuf schemas, thinned to display rates) and,
//! with `[viewer] listen`, serves the same messages live ([`live`]), also when
//! `recorder.enabled = false`.

#![warn(missing_docs)]

pub mod embed;
pub mod live;
pub mod parts;
pub mod summary;
pub mod taps;
pub mod view;

use aerobat_bus::{EventLoop, Wake};
use aerobat_messages::{s_to_ns, BusMessage, MotorCommand, ServiceHealth, HEALTH_ERROR, TOPICS};
use aerobat_recording::{Recorder, RecorderOptions, RecorderStats, TopicId};
use aerobat_runtime::{monotonic_ns, Health, RuntimeError, ServiceArgs};
use std::path::{Path, PathBuf};
use std::time::Duration;
use taps::{Batch, Tap};

/// The tap whose newest stamp bounds what a drain records: the IMU (`TOPICS[0]`), which
/// the sim publishes last in each step.
const CLOCK_TAP: usize = 0;

/// How far behind the stack's clock a drain records (ns): messages stamped later wait
/// for a later drain. In real time a service may run behind the clock's topics on a
/// loaded machine (the controller's 100 Hz attitude command behind the bridge's 1 kHz
/// motor command, the estimate behind the IMU at start-up, seen 5 ms); drained after
/// the clock passed its stamp, its message would have to be logged late (clamped).
/// Costs the file and the live view this much latency, nothing else.
pub const HOLD_BACK_NS: u64 = 50_000_000;

/// Messages a drain may hold back for later ones, count: past it (the clock stopped, the
/// sim gone, while other topics go on) everything is written at once.
const MAX_HELD: usize = 100_000;

/// How far ahead of the stack's clock a stamp may be and still be held back for a later
/// drain (ns). A message stamped further ahead (a bad or foreign stamp) is logged at the
/// clock at once with a warning: held, it would wait for the end of the file, or be
/// written at its stamp and make every later message older than the file's log time.
const FUTURE_HORIZON_NS: u64 = 1_000_000_000;

/// The batch being recorded and the messages held back for the next drain.
#[derive(Default)]
struct Batches {
    batch: Batch,
    held: Batch,
}

/// The recording side: the recorder of the current part (none if the file could not be
/// created, or once the recording stopped) and the first error.
struct Sink {
    /// The current part's file.
    path: PathBuf,
    recorder: Option<Recorder>,
    ids: Vec<TopicId>,
    /// The Foxglove topics' ids, in `view::FOXGLOVE_TOPICS` order.
    fox_ids: Vec<TopicId>,
    /// Messages written per Foxglove topic (their MCAP sequence numbers).
    fox_seq: Vec<u64>,
    /// Messages written per tap numbering its own sequence ([`Tap::local_seq`]), by tap
    /// index: numbered in write order, after the drain's sort by stamp.
    local_seq: Vec<u64>,
    /// The Foxglove view (built from every message recorded) and the live server.
    view: view::View,
    live: Option<live::Live>,
    error: Option<String>,
    /// Newest log time written, ns.
    written: u64,
    /// Newest stack clock seen in a drain (see [`Sink::drain`]), ns.
    clock: Option<u64>,
    /// Messages stamped beyond the clock plus [`FUTURE_HORIZON_NS`], count.
    future: u64,
    /// What every part starts with and how it is cut (none without a file).
    parts: Option<Parts>,
}

/// The recording's parts: what each one embeds, the limits, the ring.
struct Parts {
    /// The first part's file, which names the others ([`parts::part_path`]).
    base: PathBuf,
    /// Index of the current part.
    index: u32,
    /// Log time of the current part's first message, ns.
    first_ns: Option<u64>,
    limits: parts::Limits,
    ring: parts::Ring,
    /// The metadata and attachments of [`embed`], copied into every part.
    meta: aerobat_recording::MetadataRecord,
    files: Vec<aerobat_recording::AttachmentRecord>,
    cfg: aerobat_nodes::config::RecorderConfig,
    /// The current part's counters and why it ended once it was finished early (the
    /// floor), for the last sidecar.
    closed: Option<(RecorderStats, parts::Ended)>,
    /// Wall time of the next free-space check, ns (none: at the next drain).
    next_free_check_ns: Option<u64>,
}

/// The Foxglove view of `stack`'s vehicle.
fn view_of(stack: &aerobat_nodes::LoadedStack) -> view::View {
    let v = &stack.vehicle.vehicle;
    view::View::new(v.arm, v.actuator.f_min, v.actuator.f_max)
}

/// A part's recorder at `path`: the embedded records first (a file cut short still
/// carries them), then every topic; returns it with the raw and the Foxglove topic ids.
fn open_part(path: &Path, p: &Parts) -> Result<(Recorder, Vec<TopicId>, Vec<TopicId>), String> {
    let cfg = &p.cfg;
    path.parent()
        .map_or(Ok(()), std::fs::create_dir_all)
        .map_err(|e| format!("cannot create the recordings folder of {}: {e}", path.display()))?;
    let options = RecorderOptions {
        flush_interval_ns: s_to_ns(cfg.flush_interval_s),
        chunk_size: p.limits.chunk_size(),
        ..RecorderOptions::default()
    };
    let mut r = Recorder::create(path, options).map_err(|e| e.to_string())?;
    let mut meta = p.meta.clone();
    if cfg.rotates() {
        // which part of which recording this is (a part replays alone, but may be found alone)
        meta.entries.insert("part".into(), p.index.to_string());
        meta.entries.insert(
            "recording".into(),
            p.base
                .file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
        );
    }
    r.add_metadata(&meta).map_err(|e| e.to_string())?;
    for f in &p.files {
        r.add_attachment(f).map_err(|e| e.to_string())?;
    }
    let ids = TOPICS
        .iter()
        .map(|t| {
            let id = r.add_topic(
                t.service,
                t.schema_name,
                t.schema,
                aerobat_messages::MESSAGE_ENCODING,
            )?;
            r.set_seq_stride(id, cfg.keep_every_of(t.service));
            Ok(id)
        })
        .collect::<Result<Vec<_>, aerobat_recording::RecorderError>>()
        .map_err(|e| e.to_string())?;
    let fox_topics = if cfg.foxglove {
        &view::FOXGLOVE_TOPICS[..]
    } else {
        &[]
    };
    let fox_ids = fox_topics
        .iter()
        .map(|t| {
            let schema = (t.schema)().ok_or_else(|| format!("{}: the SDK gives no schema", t.name))?;
            r.add_topic_encoded(
                t.name,
                &aerobat_recording::TopicSchema {
                    name: &schema.name,
                    encoding: &schema.encoding,
                    data: &schema.data,
                },
                view::FOXGLOVE_ENCODING,
            )
            .map_err(|e| e.to_string())
        })
        .collect::<Result<Vec<_>, String>>()?;
    Ok((r, ids, fox_ids))
}

impl Sink {
    /// No file (`recorder.enabled = false`): the view only, for the live server.
    fn without_file(stack: &aerobat_nodes::LoadedStack, live: Option<live::Live>) -> Sink {
        Sink {
            path: PathBuf::new(),
            recorder: None,
            ids: Vec::new(),
            fox_ids: Vec::new(),
            fox_seq: vec![0; view::FOXGLOVE_TOPICS.len()],
            local_seq: Vec::new(),
            view: view_of(stack),
            live,
            error: None,
            written: 0,
            clock: None,
            future: 0,
            parts: None,
        }
    }

    fn create(path: &Path, stack: &aerobat_nodes::LoadedStack, live: Option<live::Live>) -> Sink {
        let cfg = &stack.config.recorder;
        let (meta, files) = embed::of_stack(stack).records(aerobat_runtime::version::unix_time_ns());
        let mut sink = Sink::without_file(stack, live);
        sink.parts = Some(Parts {
            base: path.into(),
            index: 0,
            first_ns: None,
            limits: parts::Limits::of(cfg),
            ring: parts::Ring::default(),
            meta,
            files,
            cfg: cfg.clone(),
            closed: None,
            next_free_check_ns: None,
        });
        // a failure is kept in `error`: run() reports it in health
        sink.open(path);
        sink
    }

    /// Opens the part at `path` as the current one; an error is logged and kept, and
    /// false returned.
    fn open(&mut self, path: &Path) -> bool {
        self.path = path.into();
        let Some(p) = self.parts.as_mut() else {
            return false;
        };
        p.first_ns = None;
        p.closed = None;
        match open_part(path, p) {
            Ok((r, ids, fox_ids)) => {
                self.recorder = Some(r);
                self.ids = ids;
                self.fox_ids = fox_ids;
                true
            }
            Err(e) => {
                tracing::error!(path = %path.display(), "not recording: {e}");
                self.error.get_or_insert(e);
                false
            }
        }
    }

    /// Ends the current part (`ended` says why) and writes its sidecar; `next` names the
    /// part that follows it. Returns whether the file was finished.
    fn end_part(&mut self, taps: &[Box<dyn Tap>], ended: parts::Ended, next: Option<&Path>) -> bool {
        // finished earlier (the floor): its counters and reason were kept
        let closed = self.parts.as_ref().and_then(|p| p.closed.clone());
        let ended = closed.as_ref().map_or(ended, |c| c.1);
        let (finished, stats) = match self.recorder.as_mut().map(|r| r.finish()) {
            Some(Ok(stats)) => (true, Some(stats)),
            Some(Err(e)) => {
                if self.error.is_none() {
                    tracing::error!(path = %self.path.display(), "finishing the recording failed: {e}");
                    self.error = Some(e.to_string());
                }
                (false, self.recorder.as_ref().map(|r| r.stats()))
            }
            None => match closed {
                Some((stats, _)) => (true, Some(stats)),
                None => (false, None),
            },
        };
        self.recorder = None;
        let part = self.parts.as_ref().map_or(0, |p| p.index);
        let mut doc = summary::sidecar(&self.path, taps, stats.as_ref(), finished, self.error.as_deref());
        doc["part"] = part.into();
        doc["ended"] = ended.name().into();
        doc["next"] = next
            .and_then(|n| n.file_name())
            .map(|n| n.to_string_lossy().into_owned())
            .into();
        let side = summary::sidecar_path(&self.path);
        let text = serde_json::to_string_pretty(&doc).unwrap_or_default();
        if let Err(e) = std::fs::write(&side, text + "\n") {
            tracing::error!(path = %side.display(), "cannot write the recording summary: {e}");
        }
        if let Some(p) = self.parts.as_mut() {
            p.closed = stats.filter(|_| finished).map(|s| (s, ended));
        }
        tracing::info!(
            path = %self.path.display(),
            finished,
            part,
            ended = ended.name(),
            received = doc["received"].as_u64(),
            messages = doc["messages"].as_u64(),
            gaps = doc["gaps"].as_u64(),
            missing = doc["missing"].as_u64(),
            restarts = doc["restarts"].as_u64(),
            error = self.error.as_deref().unwrap_or("none"),
            "recording summary"
        );
        finished
    }

    /// Before a message logged at `stamp_ns`: when the current part would pass a limit,
    /// ends it and goes on in the next part (then trims the ring).
    fn maybe_rotate(&mut self, taps: &[Box<dyn Tap>], stamp_ns: u64, health: &mut Health) {
        let (Some(r), Some(p)) = (self.recorder.as_ref(), self.parts.as_ref()) else {
            return;
        };
        let Some(ended) = p.limits.reached(p.first_ns, r.size_bytes(), stamp_ns) else {
            return;
        };
        let next = parts::part_path(&p.base, p.index + 1);
        self.end_part(taps, ended, Some(&next));
        let Some(p) = self.parts.as_mut() else { return };
        p.ring.push(self.path.clone());
        p.index += 1;
        tracing::info!(path = %next.display(), part = p.index, "recording goes on in the next part ({})", ended.name());
        if !self.open(&next) {
            // the flight goes on without a file, as when the first could not be created
            health.error();
            health.set_status(HEALTH_ERROR);
        }
        if let Some(p) = self.parts.as_mut() {
            p.ring.trim(p.limits.keep);
        }
    }

    /// The free-space floor, at most every [`parts::FREE_CHECK_PERIOD_NS`] of wall time
    /// `now_ns`: below it, the oldest finished parts go first when `keep_files` makes
    /// them expendable (a flight recorder's newest data matter most); if the space is
    /// still short, the current part is finished (readable, its sidecar says why) and
    /// nothing more is written.
    fn check_floor(&mut self, taps: &[Box<dyn Tap>], health: &mut Health, now_ns: u64) {
        let Some(p) = self.parts.as_mut() else { return };
        if self.recorder.is_none() || p.limits.floor_bytes == 0 {
            return;
        }
        if p.next_free_check_ns.is_some_and(|t| now_ns < t) {
            return;
        }
        p.next_free_check_ns = Some(now_ns.saturating_add(parts::FREE_CHECK_PERIOD_NS));
        let dir = self.path.parent().unwrap_or(Path::new(".")).to_path_buf();
        let floor = p.limits.floor_bytes;
        let mut free = match parts::free_bytes(&dir) {
            Ok(f) => f,
            Err(e) => {
                // not measurable is not full: recording goes on, the error is counted
                health.error();
                tracing::warn!(path = %dir.display(), "cannot read the free space: {e}");
                return;
            }
        };
        while free < floor && p.limits.keep > 0 && p.ring.delete_oldest("below recorder.min_free_mb") {
            match parts::free_bytes(&dir) {
                Ok(f) => free = f,
                // unreadable now: stop deleting (what is left is judged at the next check)
                Err(_) => break,
            }
        }
        if free >= floor {
            return;
        }
        let (free_mb, floor_mb) = (free as f64 / parts::MB, floor as f64 / parts::MB);
        self.fail(
            format!(
                "free space of {} is {free_mb:.1} MB, below recorder.min_free_mb = {floor_mb} MB: \
                 recording stopped, the file is finished",
                dir.display()
            ),
            health,
        );
        self.end_part(taps, parts::Ended::MinFreeMb, None);
    }

    fn fail(&mut self, e: impl std::fmt::Display, health: &mut Health) {
        health.error();
        if self.error.is_none() {
            tracing::error!(path = %self.path.display(), "recording stopped, the flight goes on: {e}");
            self.error = Some(e.to_string());
        }
        health.set_status(HEALTH_ERROR);
    }

    /// Drains every tap into `batch` (after the messages `held` back last time), records
    /// in stamp order what is not newer than the stack's clock of this drain less
    /// [`HOLD_BACK_NS`] (the clock: topics drained after the IMU may already be a step
    /// ahead, slower services a few steps behind; they wait for a later drain, so log
    /// times stay in order), holds back the rest (none when `last`, before the first IMU
    /// sample, or past [`MAX_HELD`]), flushes when due.
    fn drain(&mut self, taps: &mut [Box<dyn Tap>], b: &mut Batches, health: &mut Health, last: bool) {
        // before anything of this drain is written: below the floor nothing more is
        self.check_floor(taps, health, monotonic_ns());
        let Batches { batch, held } = b;
        batch.clear();
        for p in &held.items {
            batch.push_from(held, p);
        }
        held.clear();
        let carried = batch.items.len();
        for (i, t) in taps.iter_mut().enumerate() {
            if let Err(e) = t.drain_into(i, batch) {
                health.error();
                tracing::warn!(topic = t.topic().service, "drain: {e}");
            }
        }
        // The stack's clock for this drain: the older of the newest IMU sample and the
        // newest motor command (the first and last links of the step chain; the taps are
        // drained one after the other while the chain runs on, so the older one bounds
        // what every topic has delivered), else the newest IMU sample (no bridge).
        let newest = |tap: Option<usize>| {
            batch.items[carried..]
                .iter()
                .filter(|p| Some(p.tap) == tap)
                .map(|p| p.stamp_ns)
                .max()
        };
        let motor_tap = taps
            .iter()
            .position(|t| t.topic().service == MotorCommand::TOPIC.service);
        let clock = match (newest(Some(CLOCK_TAP)), newest(motor_tap)) {
            (Some(i), Some(m)) => Some(i.min(m)),
            (i, m) => i.or(m),
        };
        if let Some(c) = clock {
            self.clock = Some(self.clock.map_or(c, |k| k.max(c)));
        }
        if let Some(c) = self.clock {
            for p in batch.items.iter_mut() {
                if p.stamp_ns > c.saturating_add(FUTURE_HORIZON_NS) {
                    self.future += 1;
                    aerobat_runtime::log_sparse(
                        self.future,
                        "a message stamped far ahead of the stack's clock is logged at the clock",
                        &format_args!(
                            "{} stamped {} ns, clock {c} ns",
                            taps[p.tap].topic().service,
                            p.stamp_ns
                        ),
                    );
                    p.stamp_ns = c.max(self.written);
                }
            }
        }
        // Health is published on the wall clock and stamped with each service's newest
        // input (0 for a service without one yet): log it at the stack time reached so
        // far, so log times stay monotonic without warnings (the payload is unchanged).
        for p in batch.items.iter_mut() {
            if taps[p.tap].topic().service == ServiceHealth::TOPIC.service {
                p.stamp_ns = p.stamp_ns.max(self.written);
            }
        }
        batch.items.sort_by_key(|p| p.stamp_ns);
        // a drain between two IMU samples keeps the clock it had: writing what it holds
        // would log the slow services' late messages out of order (unless the clock
        // stopped while messages pile up: the sim gone, a bound on memory)
        let cut = match clock.or(self.clock) {
            Some(w) if !last => batch
                .items
                .partition_point(|p| p.stamp_ns <= w.saturating_sub(HOLD_BACK_NS)),
            _ => batch.items.len(),
        };
        let cut = if batch.items.len() - cut > MAX_HELD {
            batch.items.len()
        } else {
            cut
        };
        for p in &batch.items[cut..] {
            held.push_from(batch, p);
        }
        for p in &batch.items[..cut] {
            // a message and the Foxglove messages built from it go into one part
            self.maybe_rotate(taps, p.stamp_ns, health);
            health.received(p.stamp_ns);
            let bytes = &batch.bytes[p.start..p.start + p.len];
            self.written = self.written.max(p.stamp_ns);
            let service = taps[p.tap].topic().service;
            let (recorder, live, fox_ids, fox_seq) =
                (&mut self.recorder, &self.live, &self.fox_ids, &mut self.fox_seq);
            let mut failed = None;
            let mut record = |id: TopicId, seq: u64, bytes: &[u8]| {
                let Some(r) = recorder.as_mut() else { return };
                match r.record(id, seq, p.stamp_ns, p.stamp_ns, bytes) {
                    Ok(()) => health.published(),
                    Err(e) if e.is_fatal() => failed = Some(e),
                    Err(e) => {
                        health.error();
                        tracing::warn!("{e}");
                    }
                }
            };
            if !self.ids.is_empty() {
                let seq = if taps[p.tap].local_seq() {
                    if self.local_seq.len() < taps.len() {
                        self.local_seq.resize(taps.len(), 0);
                    }
                    self.local_seq[p.tap] += 1;
                    self.local_seq[p.tap] - 1
                } else {
                    p.seq
                };
                record(self.ids[p.tap], seq, bytes);
            }
            if !fox_ids.is_empty() || live.is_some() {
                self.view.feed(service, p.stamp_ns, bytes, &mut |o| {
                    if let Some(l) = live {
                        l.send(o.topic, o.stamp_ns, o.bytes);
                    }
                    if let Some(&id) = fox_ids.get(o.topic) {
                        record(id, fox_seq[o.topic], o.bytes);
                        fox_seq[o.topic] += 1;
                    }
                });
            }
            if let Some(e) = failed {
                self.fail(e, health);
            }
            if let (Some(parts), Some(_)) = (self.parts.as_mut(), self.recorder.as_ref()) {
                parts.first_ns.get_or_insert(p.stamp_ns);
            }
        }
        if let Some(Err(e)) = self.recorder.as_mut().map(|r| r.maybe_flush(monotonic_ns())) {
            self.fail(e, health);
        }
    }
}

/// Runs the service until SIGINT or SIGTERM.
pub fn run(args: &ServiceArgs) -> Result<(), RuntimeError> {
    let mut service = aerobat_runtime::start("recorder", args)?;
    // iceoryx2 installs its SIGINT/SIGTERM handler lazily, at the first check: do it now,
    // before the ports show, so that an early SIGTERM is a clean stop (not a kill).
    if !service.bus.wait(Duration::ZERO) {
        return Ok(());
    }
    let cfg = service.config().recorder.clone();
    // The WaitSet first: it installs the SIGTERM handling before the subscribers show.
    let waitset = service.bus.waitset()?;
    let mut lp = EventLoop::new(&waitset);
    let drain_tick = lp.every(Duration::from_millis(cfg.drain_period_ms))?;
    let mut taps = taps::open_all(&service.bus, &cfg)?;
    let live = start_live(&service.config().viewer.clone(), &mut service.health);
    let mut sink = if cfg.enabled {
        let now = std::time::SystemTime::now();
        let path = summary::recording_path(&service.config().stack.recordings, &cfg.file, now);
        tracing::info!(path = %path.display(), "recording to");
        Some(Sink::create(&path, &service.stack, live))
    } else {
        tracing::info!("recording disabled (recorder.enabled = false)");
        live.map(|l| Sink::without_file(&service.stack, Some(l)))
    };
    service.ready();
    let health = &mut service.health;
    if sink.as_ref().is_some_and(|s| s.error.is_some()) {
        health.set_status(HEALTH_ERROR);
    }
    let mut batch = Batches::default();
    // what the taps hold is written even after a failed wait: nothing received is lost
    let served = aerobat_runtime::serve(
        &lp,
        health,
        |h| h,
        |health, wake| {
            if wake == Wake::Tick(drain_tick) {
                match sink.as_mut() {
                    Some(s) => s.drain(&mut taps, &mut batch, health, false),
                    None => taps.iter_mut().enumerate().for_each(|(i, t)| {
                        batch.batch.clear();
                        let _ = t.drain_into(i, &mut batch.batch);
                    }),
                }
            }
            Ok(())
        },
    );
    if let Some(mut s) = sink {
        s.drain(&mut taps, &mut batch, health, true);
        if cfg.enabled {
            s.end_part(&taps, parts::Ended::Stopped, None);
        }
    }
    served
}

/// The live server of `[viewer]`, `None` when off. A bad address was refused when the
/// config was loaded; one that cannot be served (in use, not this host's) is logged at
/// error level and the recorder goes on without it (the flight and its file matter more).
fn start_live(cfg: &aerobat_nodes::config::ViewerConfig, health: &mut Health) -> Option<live::Live> {
    let addr = match cfg.address() {
        Ok(a) => a?,
        Err(e) => {
            tracing::error!("viewer.listen: {e}; no live view");
            health.error();
            return None;
        }
    };
    match live::Live::start(addr) {
        Ok(l) => {
            if !l.addr().ip().is_loopback() {
                tracing::warn!(addr = %l.addr(), "the live viewer is reachable from the network (no authentication)");
            }
            tracing::info!(addr = %l.addr(), "live Foxglove viewer: ws://{}", l.addr());
            Some(l)
        }
        Err(e) => {
            tracing::error!("{e}; no live view, recording goes on");
            health.error();
            None
        }
    }
}
