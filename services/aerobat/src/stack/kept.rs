//! What the recorder kept of a flight: its files (a restarted recorder starts a new one),
//! what their sidecars say, and the spans of the flight that no file holds.
//!
//! A flight's recording is whole when every file was finished (its sidecar says so, with
//! no error). Anything else is a lost recording: `fly` reports what and where, and exits
//! with status 1. A file its recorder did not finish (killed, or stopped by an error) lost the span
//! from its newest message to the oldest of the next file (the restarted recorder's), or
//! to the flight's end: the state estimate, published every step and kept for no late
//! subscriber (unlike the IMU, whose newest 256 ms a restarted recorder receives), dates
//! both ends. A
//! hole inside one file is not a recording loss (the sim was down, say; messages the
//! recorder missed on the bus are its sidecar's gaps). Only the files next to an
//! unfinished one are read, so a clean flight costs no second read.

use aerobat_messages::{ns_to_s, BusMessage, StateEstimate};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// A span of the flight no recording file holds, stack time, s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LostSpan {
    /// Newest state-estimate stamp in the unfinished file, s.
    pub from_s: f64,
    /// Oldest state-estimate stamp in the next file (the flight's last step when there is
    /// none), s.
    pub to_s: f64,
}

/// What the recorder kept of one flight.
#[derive(Debug, Default, Serialize)]
pub struct Kept {
    /// The flight's recording files, oldest first.
    pub files: Vec<String>,
    /// Messages in the files (their sidecars), count.
    pub messages: u64,
    /// Sequence gaps the recorder saw on the bus (their sidecars), count.
    pub gaps: u64,
    /// What went wrong, one line per file or span (empty: the recording is whole).
    pub problems: Vec<String>,
    /// The spans of the flight no file holds.
    pub lost: Vec<LostSpan>,
}

impl Kept {
    /// The recording holds the whole flight.
    pub fn is_whole(&self) -> bool {
        self.problems.is_empty()
    }
}

/// The files a recording at `first` was written to: `first`, then the files a restarted
/// recorder opened beside it (`NAME-1.EXT`, `NAME-2.EXT`, ..., as
/// `aerobat_service_recorder::summary::recording_path` names them).
pub fn files_of(first: &Path) -> Vec<PathBuf> {
    let name = first
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    let (stem, ext) = match name.rsplit_once('.') {
        Some((s, e)) => (s.to_string(), format!(".{e}")),
        None => (name.clone(), String::new()),
    };
    let dir = first.parent().unwrap_or(Path::new("."));
    let mut files: Vec<PathBuf> = vec![first.to_path_buf()];
    files.extend(
        (1..)
            .map(|n| dir.join(format!("{stem}-{n}{ext}")))
            .take_while(|p| p.is_file()),
    );
    files.retain(|p| p.is_file());
    files
}

/// Checks the recording of a flight whose first file is `first` and whose last sim step
/// was stamped `end_ns`.
pub fn check(first: &Path, end_ns: u64) -> Kept {
    let files = files_of(first);
    let mut kept = Kept {
        files: files.iter().map(|p| p.display().to_string()).collect(),
        ..Kept::default()
    };
    if files.is_empty() {
        kept.problems
            .push(format!("no recording was written at `{}`", first.display()));
        return kept;
    }
    let finished: Vec<bool> = files.iter().map(|f| sidecar(f, &mut kept)).collect();
    kept.lost = lost_spans(&files, &finished, end_ns, &mut kept.problems);
    for s in &kept.lost {
        kept.problems.push(format!(
            "{:.3} s of the flight are in no file (t = {:.3} .. {:.3} s)",
            s.to_s - s.from_s,
            s.from_s,
            s.to_s
        ));
    }
    kept
}

/// Adds `file`'s sidecar counts to `kept`, and a problem when it is missing, unreadable,
/// not finished or names an error; whether the file was finished without error.
fn sidecar(file: &Path, kept: &mut Kept) -> bool {
    let path = aerobat_service_recorder::summary::sidecar_path(file);
    let doc = std::fs::read_to_string(&path)
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
    let Some(doc) = doc else {
        kept.problems.push(format!(
            "`{}` has no summary `{}`: its recorder was killed or never finished it",
            file.display(),
            path.display()
        ));
        return false;
    };
    let get = |k: &str| doc.get(k).and_then(|x| x.as_u64()).unwrap_or(0);
    kept.messages += get("messages");
    kept.gaps += get("gaps");
    if let Some(e) = doc.get("error").and_then(|e| e.as_str()) {
        kept.problems
            .push(format!("`{}`: the recorder failed: {e}", file.display()));
        false
    } else if doc.get("finished").and_then(|f| f.as_bool()) != Some(true) {
        kept.problems
            .push(format!("`{}` was not finished", file.display()));
        false
    } else {
        true
    }
}

/// The span each unfinished file lost: from its newest estimate stamp to the oldest of the
/// next file, or to `end_ns` for the last.
fn lost_spans(
    files: &[PathBuf],
    finished: &[bool],
    end_ns: u64,
    problems: &mut Vec<String>,
) -> Vec<LostSpan> {
    let mut edges = |f: &Path| -> Option<(u64, u64)> {
        let r = aerobat_recording::open(f)
            .map_err(|e| problems.push(format!("`{}` cannot be read: {e}", f.display())))
            .ok()?;
        let mut est = r
            .topic_messages(StateEstimate::TOPIC.service)
            .map(|m| m.log_time_ns);
        let first = est.next()?;
        Some((first, est.last().unwrap_or(first)))
    };
    let mut lost = Vec::new();
    for (i, f) in files.iter().enumerate().filter(|(i, _)| !finished[*i]) {
        let Some((_, from)) = edges(f) else { continue };
        let to = match files.get(i + 1) {
            Some(next) => edges(next).map(|(first, _)| first),
            None => Some(end_ns),
        };
        if let Some(to) = to.filter(|&t| t > from) {
            lost.push(LostSpan {
                from_s: ns_to_s(from),
                to_s: ns_to_s(to),
            });
        }
    }
    lost
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_files_of_a_recording_are_the_first_and_its_restarts_in_order() {
        // GIVEN a folder with a flight's first file, two restart files, an unrelated
        // recording whose name starts alike, and a gap in the numbering
        let dir = tempfile::tempdir().unwrap();
        for n in [
            "hover.mcap",
            "hover-1.mcap",
            "hover-2.mcap",
            "hover-long.mcap",
            "hover-4.mcap",
        ] {
            std::fs::write(dir.path().join(n), b"x").unwrap();
        }
        // WHEN the flight's files are listed
        let files = files_of(&dir.path().join("hover.mcap"));
        // THEN they are the first and the consecutive restarts, nothing else
        let names: Vec<_> = files
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().to_string())
            .collect();
        assert_eq!(names, ["hover.mcap", "hover-1.mcap", "hover-2.mcap"]);
    }

    #[test]
    fn a_missing_or_failed_sidecar_is_a_problem_and_a_finished_one_is_not() {
        // GIVEN three files: finished, failed (disk full), and without a sidecar
        let dir = tempfile::tempdir().unwrap();
        let write = |name: &str, side: Option<&str>| {
            let p = dir.path().join(name);
            std::fs::write(&p, b"x").unwrap();
            if let Some(s) = side {
                std::fs::write(dir.path().join(format!("{name}.json")), s).unwrap();
            }
            p
        };
        let ok = write(
            "a.mcap",
            Some(r#"{"finished": true, "error": null, "messages": 7, "gaps": 1}"#),
        );
        let full = write(
            "b.mcap",
            Some(r#"{"finished": false, "error": "No space left on device", "messages": 3}"#),
        );
        let none = write("c.mcap", None);
        // WHEN each sidecar is read
        let mut k = Kept::default();
        sidecar(&ok, &mut k);
        // THEN the finished one adds its counts and no problem
        assert_eq!((k.messages, k.gaps, k.problems.len()), (7, 1, 0));
        // AND the failed one names the recorder's error, the missing one the killed recorder
        sidecar(&full, &mut k);
        sidecar(&none, &mut k);
        assert_eq!(k.messages, 10);
        assert!(
            k.problems[0].contains("No space left on device"),
            "{:?}",
            k.problems
        );
        assert!(k.problems[1].contains("killed"), "{:?}", k.problems);
        assert!(!k.is_whole());
    }

    /// An MCAP file at `path` holding state estimates stamped `stamps_ms`, finished or cut
    /// off before its footer as a killed recorder leaves it.
    fn estimate_file(path: &Path, stamps_ms: impl Iterator<Item = u64>, finish: bool) {
        use aerobat_recording::{Recorder, RecorderOptions};
        let t = StateEstimate::TOPIC;
        let mut r = Recorder::create(path, RecorderOptions::default()).unwrap();
        let id = r
            .add_topic(
                t.service,
                t.schema_name,
                t.schema,
                aerobat_messages::MESSAGE_ENCODING,
            )
            .unwrap();
        for (seq, ms) in stamps_ms.enumerate() {
            r.record(id, seq as u64, ms * 1_000_000, ms * 1_000_000, &[0u8; 8])
                .unwrap();
        }
        if finish {
            r.finish().unwrap();
        } else {
            r.flush().unwrap();
            std::mem::forget(r);
        }
    }

    #[test]
    fn an_unfinished_file_lost_the_span_to_the_next_file_or_to_the_end() {
        // GIVEN a killed recorder's file with estimates every ms over 0..1 s (cut off after its
        // last flush), its restart's file from 1.4 s to 2 s with a 0.3 s hole inside (the
        // sim was down), finished, and a flight that ran to 2.5 s
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("f.mcap");
        estimate_file(&a, 0..1000, false);
        estimate_file(
            &dir.path().join("f-1.mcap"),
            (1400..2001).filter(|ms| !(1500..1800).contains(ms)),
            true,
        );
        let files = files_of(&a);
        // WHEN the lost spans are found
        let mut problems = Vec::new();
        let lost = lost_spans(&files, &[false, true], 2_500_000_000, &mut problems);
        // THEN the one lost span is the restart's, to the ms: the hole inside a finished
        // file is none, nor the end after a finished file
        assert!(problems.is_empty(), "{problems:?}");
        assert_eq!(
            lost,
            [LostSpan {
                from_s: 0.999,
                to_s: 1.4
            }]
        );
        // AND when the last file is the unfinished one, it lost the span to the flight's end
        let lost = lost_spans(&files, &[true, false], 2_500_000_000, &mut problems);
        assert_eq!(
            lost,
            [LostSpan {
                from_s: 2.0,
                to_s: 2.5
            }]
        );
    }
}
