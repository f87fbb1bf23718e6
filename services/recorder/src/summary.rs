//! The file name and the sidecar summary (`<file>.json`).

use crate::taps::Tap;
use aerobat_recording::RecorderStats;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// UTC `yyyymmdd-hhmmss` of `t` (civil calendar from days since 1970, Hinnant's
/// algorithm; no time-zone database needed).
pub fn utc_stamp(t: SystemTime) -> String {
    let secs = t.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}{month:02}{day:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

/// `<recordings>/<file>`, or `<recordings>/flight-<UTC yyyymmdd-hhmmss>.mcap` when `file`
/// is empty; with `-1`, `-2`... after the stem when that file or one of its parts
/// (`<stem>.<n>.mcap`, [`crate::parts`]) exists already.
pub fn recording_path(recordings: &Path, file: &str, now: SystemTime) -> PathBuf {
    if !file.is_empty() {
        // a restarted recorder never overwrites the file of its previous run
        let path = recordings.join(file);
        let (stem, ext) = match file.rsplit_once('.') {
            Some((s, e)) => (s.to_string(), format!(".{e}")),
            None => (file.to_string(), String::new()),
        };
        let mut p = path.clone();
        let mut n = 1;
        // (only files: anything else in the way is an error to report, not to dodge)
        while crate::parts::taken(&p) {
            p = recordings.join(format!("{stem}-{n}{ext}"));
            n += 1;
        }
        return p;
    }
    let base = format!("flight-{}", utc_stamp(now));
    let mut path = recordings.join(format!("{base}.mcap"));
    let mut n = 1;
    while path.exists() || crate::parts::taken(&path) {
        path = recordings.join(format!("{base}-{n}.mcap"));
        n += 1;
    }
    path
}

/// The sidecar's path: `<file>.json`.
pub fn sidecar_path(recording: &Path) -> PathBuf {
    let mut s = recording.as_os_str().to_owned();
    s.push(".json");
    PathBuf::from(s)
}

/// The sidecar document: per topic the messages received from the bus and recorded and
/// the sequence gaps (messages missing), publisher restarts and steps back seen on the
/// bus; the totals; the path; whether the file was finished, and the first error.
/// `recorded`, `messages` and `bytes` are this file's; `received`, `gaps`, `missing`,
/// `restarts` and `backwards` are the bus side since the recording began (a part of a
/// rotated recording counts them up to its end). The recorder adds `part`, `ended` and
/// `next` (see [`crate`]).
pub fn sidecar(
    path: &Path,
    taps: &[Box<dyn Tap>],
    stats: Option<&RecorderStats>,
    finished: bool,
    error: Option<&str>,
) -> serde_json::Value {
    let mut total = (0u64, 0u64, 0u64, 0u64, 0u64, 0u64);
    let topics: Vec<_> = taps
        .iter()
        .map(|t| {
            let s = t.stats();
            let (gaps, missing, restarts, backwards) = s.totals();
            let recorded = stats
                .and_then(|r| r.topic(t.topic().service))
                .map_or(0, |r| r.messages);
            total.0 += s.received;
            total.1 += recorded;
            total.2 += gaps;
            total.3 += missing;
            total.4 += restarts;
            total.5 += backwards;
            serde_json::json!({
                "topic": t.topic().service,
                "received": s.received,
                "recorded": recorded,
                "gaps": gaps,
                "missing": missing,
                "restarts": restarts,
                "backwards": backwards,
            })
        })
        .collect();
    // the Foxglove view's topics: recorded only (built here, not received)
    let foxglove: serde_json::Map<String, serde_json::Value> = crate::view::FOXGLOVE_TOPICS
        .iter()
        .filter_map(|t| {
            let n = stats?.topic(t.name)?.messages;
            Some((t.name.to_string(), n.into()))
        })
        .collect();
    serde_json::json!({
        "path": path.display().to_string(),
        "finished": finished,
        "error": error,
        "received": total.0,
        "messages": total.1,
        "gaps": total.2,
        "missing": total.3,
        "restarts": total.4,
        "backwards": total.5,
        "log_time_clamped": stats.map_or(0, |s| s.log_time_clamped),
        "bytes": stats.map_or(0, |s| s.bytes_written),
        "topics": topics,
        "foxglove": foxglove,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn a_restarted_recorder_never_reuses_a_name_whose_parts_remain() {
        // GIVEN a folder where the ring left only part 2 of `x.mcap`
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("x.2.mcap"), b"").unwrap();
        let now = UNIX_EPOCH + Duration::from_secs(951_782_400);
        // WHEN a new recording named `x.mcap` (or by date, with such a part) is placed
        std::fs::write(dir.path().join("flight-20000229-000000.1.mcap"), b"").unwrap();
        // THEN it takes the next free stem, whose parts cannot meet the old ones
        assert_eq!(
            recording_path(dir.path(), "x.mcap", now),
            dir.path().join("x-1.mcap")
        );
        assert_eq!(
            recording_path(dir.path(), "", now),
            dir.path().join("flight-20000229-000000-1.mcap")
        );
        assert_eq!(
            recording_path(dir.path(), "y.mcap", now),
            dir.path().join("y.mcap")
        );
    }

    #[test]
    fn utc_stamp_matches_known_dates() {
        // GIVEN instants whose UTC date is known (epoch, a leap day, the 2000 boundary)
        // THEN the civil conversion gives them
        let at = |s: u64| utc_stamp(UNIX_EPOCH + Duration::from_secs(s));
        assert_eq!(at(0), "19700101-000000");
        assert_eq!(at(951_782_400), "20000229-000000");
        assert_eq!(at(1_709_251_199), "20240229-235959");
        assert_eq!(at(946_684_799), "19991231-235959");
    }
}
