use super::{DiveError, DiveReader};
use std::collections::BTreeMap;
use types::Message;

/// A silence on a channel: no message for longer than 3× the channel's median period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gap {
    /// Time of the last message before the silence, s on the dive clock.
    pub from_s: f64,
    /// Time of the first message after it, s.
    pub to_s: f64,
}

impl Gap {
    /// Length of the silence, s.
    pub fn duration_s(&self) -> f64 {
        self.to_s - self.from_s
    }
}

/// A message whose time is earlier than the one that arrived before it on its channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeStep {
    /// Zero-based index of the message among its channel's, in arrival (file) order.
    pub index: u64,
    /// Time of the message before it, s.
    pub from_s: f64,
    /// Its time, s.
    pub to_s: f64,
}

/// What one channel of a dive holds, over time.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelStats {
    /// The channel.
    pub channel: String,
    /// Messages.
    pub count: u64,
    /// Earliest message time, s.
    pub first_s: f64,
    /// Latest message time, s.
    pub last_s: f64,
    /// Mean rate over the span, Hz (None with fewer than two distinct times).
    pub mean_rate_hz: Option<f64>,
    /// Median time between consecutive messages, s (None without a positive step).
    pub median_period_s: Option<f64>,
    /// Silences longer than 3× the median period, in time order. Measured against the latest
    /// time seen so far, so the step back to normal after a clock jumped backwards is no gap.
    pub gaps: Vec<Gap>,
    /// Times that went backwards (data kept, flagged).
    pub backwards: Vec<TimeStep>,
    /// Messages with the same time as the one before them.
    pub repeated: u64,
}

impl ChannelStats {
    /// Span from the first to the last message, s.
    pub fn span_s(&self) -> f64 {
        self.last_s - self.first_s
    }

    /// Computes the statistics of one channel from its message times in arrival order.
    pub fn from_times(channel: &str, times: &[f64]) -> Option<ChannelStats> {
        let (&first, rest) = times.split_first()?;
        let mut steps: Vec<f64> = times
            .windows(2)
            .map(|w| w[1] - w[0])
            .filter(|d| *d > 0.0)
            .collect();
        let median_period_s = types::stats::median(&mut steps);
        let (mut lo, mut hi) = (first, first);
        let mut backwards = Vec::new();
        let mut gaps = Vec::new();
        let mut repeated = 0;
        let mut previous = first;
        for (i, &t) in rest.iter().enumerate() {
            if t < previous {
                backwards.push(TimeStep {
                    index: i as u64 + 1,
                    from_s: previous,
                    to_s: t,
                });
            } else if t == previous {
                repeated += 1;
            }
            if let Some(p) = median_period_s
                && t - hi > 3.0 * p
            {
                gaps.push(Gap { from_s: hi, to_s: t });
            }
            lo = lo.min(t);
            hi = hi.max(t);
            previous = t;
        }
        let span = hi - lo;
        Some(ChannelStats {
            channel: channel.to_string(),
            count: times.len() as u64,
            first_s: lo,
            last_s: hi,
            mean_rate_hz: (span > 0.0).then(|| (times.len() - 1) as f64 / span),
            median_period_s,
            gaps,
            backwards,
            repeated,
        })
    }
}

/// The statistics `inspecsub log info` prints: per channel counts, rates, span, gaps and clock
/// problems.
#[derive(Debug, Clone, PartialEq)]
pub struct LogStats {
    /// One entry per channel with messages, in channel-name order.
    pub channels: Vec<ChannelStats>,
}

impl LogStats {
    /// Reads a whole dive in arrival order (what exposes clocks going backwards). Holds one f64 per
    /// message.
    pub fn from_reader(reader: &DiveReader) -> Result<LogStats, DiveError> {
        let mut times: BTreeMap<&'static str, Vec<f64>> = BTreeMap::new();
        for msg in reader.messages_in_file_order()? {
            let msg = msg?;
            times.entry(msg.channel()).or_default().push(msg.time());
        }
        Ok(Self::from_times(&times))
    }

    /// Statistics of messages given in arrival order.
    pub fn from_messages<'a>(messages: impl IntoIterator<Item = &'a Message>) -> LogStats {
        let mut times: BTreeMap<&'static str, Vec<f64>> = BTreeMap::new();
        for msg in messages {
            times.entry(msg.channel()).or_default().push(msg.time());
        }
        Self::from_times(&times)
    }

    fn from_times(times: &BTreeMap<&'static str, Vec<f64>>) -> LogStats {
        LogStats {
            channels: times
                .iter()
                .filter_map(|(c, t)| ChannelStats::from_times(c, t))
                .collect(),
        }
    }

    /// Messages in all.
    pub fn message_count(&self) -> u64 {
        self.channels.iter().map(|c| c.count).sum()
    }

    /// Earliest and latest message time over all channels, s.
    pub fn time_range(&self) -> Option<(f64, f64)> {
        self.channels.iter().fold(None, |acc, c| match acc {
            None => Some((c.first_s, c.last_s)),
            Some((a, b)) => Some((a.min(c.first_s), b.max(c.last_s))),
        })
    }

    /// The statistics of one channel.
    pub fn channel(&self, name: &str) -> Option<&ChannelStats> {
        self.channels.iter().find(|c| c.channel == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_clock_reset_is_one_backward_step_and_no_gap() {
        // 10 Hz, then the clock jumps back 0.35 s and carries on.
        let mut t: Vec<f64> = (0..20).map(|i| i as f64 * 0.1).collect();
        t.extend((0..20).map(|i| 1.55 + i as f64 * 0.1));
        let s = ChannelStats::from_times("depth", &t).unwrap();
        assert_eq!(s.backwards.len(), 1);
        assert_eq!(s.backwards[0].index, 20);
        assert!(s.gaps.is_empty(), "{:?}", s.gaps);
        assert!((s.median_period_s.unwrap() - 0.1).abs() < 1e-12);
    }
}
