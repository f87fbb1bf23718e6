//! Per-topic bookkeeping: message counts, sequence gaps and publisher restarts.

/// What one sequence number tells about the stream it belongs to.
///
/// Returned by [`TopicStats::observe_seq`]; the recorder logs the interesting cases.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqEvent {
    /// The first message of the topic, or exactly the expected successor.
    InOrder,
    /// The sequence jumped forward: `missing` messages were never seen.
    Gap {
        /// The sequence number that should have come (previous + 1).
        expected: u64,
        /// How many sequence numbers were skipped.
        missing: u64,
    },
    /// The sequence went back to 0 after other messages: the publisher restarted.
    Restart {
        /// The last sequence number seen before the restart.
        previous: u64,
    },
    /// The sequence went back but not to 0: a duplicate, a reordering, or a restarted publisher
    /// whose first messages were missed.
    Backwards {
        /// The sequence number that should have come (previous + 1).
        expected: u64,
    },
}

/// Counters of one recorded topic.
///
/// Sequence numbers are those passed to [`crate::Recorder::record`] (full 64 bits). A gap is a
/// forward jump (`seq > previous + 1`), a restart a return to 0 (the bus restarts a killed
/// publisher's sequence at 0), "backwards" any other step back. After a restart or a step back
/// the next expected number is `seq + 1` again, so a gap after a restart is counted too.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TopicStats {
    /// The topic name.
    pub topic: String,
    /// Messages accepted into a chunk (in the file once flushed).
    pub messages: u64,
    /// Payload bytes written (without the 4-byte CDR header).
    pub payload_bytes: u64,
    /// First sequence number seen.
    pub first_seq: Option<u64>,
    /// Last sequence number seen.
    pub last_seq: Option<u64>,
    /// Forward jumps in the sequence.
    pub gaps: u64,
    /// Sequence numbers skipped by all the gaps together.
    pub missing: u64,
    /// Returns of the sequence to 0 (publisher restarts).
    pub restarts: u64,
    /// Steps back to a number other than 0 (duplicates, reordering).
    pub backwards: u64,
    /// Messages whose log time was older than the file's latest and were written with the latest.
    pub log_time_clamped: u64,
    /// Messages refused because the recorder had failed or finished.
    pub dropped: u64,
    /// Expected step between consecutive sequence numbers: 1, or N for a topic thinned
    /// to every N-th message (0 counts as 1).
    pub stride: u64,
}

impl TopicStats {
    /// Empty counters for `topic`.
    pub fn new(topic: &str) -> Self {
        Self {
            topic: topic.to_owned(),
            ..Self::default()
        }
    }

    /// Folds one sequence number into the gap and restart counters and says what it was.
    pub fn observe_seq(&mut self, seq: u64) -> SeqEvent {
        let event = match self.last_seq {
            None => SeqEvent::InOrder,
            Some(previous) => {
                let expected = previous.wrapping_add(self.stride.max(1));
                if seq == expected {
                    SeqEvent::InOrder
                } else if seq > expected {
                    SeqEvent::Gap {
                        expected,
                        missing: seq - expected,
                    }
                } else if seq == 0 {
                    SeqEvent::Restart { previous }
                } else {
                    SeqEvent::Backwards { expected }
                }
            }
        };
        match event {
            SeqEvent::InOrder => {}
            SeqEvent::Gap { missing, .. } => {
                self.gaps += 1;
                self.missing += missing;
            }
            SeqEvent::Restart { .. } => self.restarts += 1,
            SeqEvent::Backwards { .. } => self.backwards += 1,
        }
        self.first_seq.get_or_insert(seq);
        self.last_seq = Some(seq);
        event
    }
}

/// Counters of a whole recording, as [`crate::Recorder::stats`] and
/// [`crate::Recorder::finish`] report them.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RecorderStats {
    /// Messages accepted into a chunk, all topics (in the file once flushed).
    pub messages: u64,
    /// Bytes handed to the file so far (a flush makes them all reach it).
    pub bytes_written: u64,
    /// Flushes that ended a chunk (timed, explicit and the final one).
    pub flushes: u64,
    /// Messages written with a clamped log time, all topics.
    pub log_time_clamped: u64,
    /// Messages refused after a failure or after finishing, all topics.
    pub dropped: u64,
    /// One entry per topic, in the order the topics were added.
    pub topics: Vec<TopicStats>,
}

impl RecorderStats {
    /// Sequence gaps over all topics.
    pub fn gaps(&self) -> u64 {
        self.topics.iter().map(|t| t.gaps).sum()
    }

    /// Publisher restarts over all topics.
    pub fn restarts(&self) -> u64 {
        self.topics.iter().map(|t| t.restarts).sum()
    }

    /// The counters of `topic`, if it was added.
    pub fn topic(&self, topic: &str) -> Option<&TopicStats> {
        self.topics.iter().find(|t| t.topic == topic)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_restarts_and_steps_back_are_counted() {
        // GIVEN a topic whose publisher skips, restarts and repeats numbers
        let mut stats = TopicStats::new("/t");
        let seqs = [5, 6, 7, 10, 11, 0, 1, 3, 3, 2, 4];
        // WHEN every number is observed
        let events: Vec<SeqEvent> = seqs.iter().map(|&s| stats.observe_seq(s)).collect();
        // THEN the first number is in order whatever it is, each jump is a gap with its size,
        // the return to 0 is a restart, and other steps back are "backwards"
        assert_eq!(events[0], SeqEvent::InOrder);
        assert_eq!(
            events[3],
            SeqEvent::Gap {
                expected: 8,
                missing: 2
            }
        );
        assert_eq!(events[5], SeqEvent::Restart { previous: 11 });
        assert_eq!(
            events[7],
            SeqEvent::Gap {
                expected: 2,
                missing: 1
            }
        );
        assert_eq!(events[8], SeqEvent::Backwards { expected: 4 });
        assert_eq!(events[9], SeqEvent::Backwards { expected: 4 });
        assert_eq!(
            events[10],
            SeqEvent::Gap {
                expected: 3,
                missing: 1
            }
        );
        assert_eq!((stats.gaps, stats.missing), (3, 4));
        assert_eq!((stats.restarts, stats.backwards), (1, 2));
        assert_eq!((stats.first_seq, stats.last_seq), (Some(5), Some(4)));
    }

    #[test]
    fn a_thinned_stream_counts_gaps_in_its_own_steps() {
        // GIVEN a topic thinned to every 10th sequence number
        let mut stats = TopicStats {
            stride: 10,
            ..TopicStats::new("/t")
        };
        // WHEN the kept numbers come, one of them lost, then a restart
        let events: Vec<SeqEvent> = [0, 10, 20, 40, 50, 0]
            .iter()
            .map(|&s| stats.observe_seq(s))
            .collect();
        // THEN only the lost one is a gap (of 10 numbers) and the return to 0 a restart
        assert_eq!(
            events[3],
            SeqEvent::Gap {
                expected: 30,
                missing: 10
            }
        );
        assert_eq!(events[5], SeqEvent::Restart { previous: 50 });
        assert_eq!((stats.gaps, stats.missing, stats.restarts), (1, 10, 1));
    }

    #[test]
    fn a_clean_stream_has_no_events() {
        // GIVEN a contiguous sequence starting anywhere
        let mut stats = TopicStats::new("/t");
        // WHEN it is observed
        for s in 1000..2000 {
            assert_eq!(stats.observe_seq(s), SeqEvent::InOrder);
        }
        // THEN nothing is counted
        assert_eq!(
            (stats.gaps, stats.missing, stats.restarts, stats.backwards),
            (0, 0, 0, 0)
        );
    }
}
