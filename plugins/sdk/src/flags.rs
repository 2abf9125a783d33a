//! Per-sample flags: a bit set, printed as `|`-separated words in the results CSV.

/// One flag bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Flag(pub u32);

/// The flags with their words, in print order (the order of their bits). The words are an
/// interface (results CSV).
pub const FLAG_WORDS: &[(Flag, &str, &str)] = &[
    (
        Flag::NEAR_VERTICAL,
        "near_vertical",
        "zenith within the configured limit of 0 or 180 deg: azimuth and sighting are ill-conditioned and left empty; heading (alpha + phi) is reported",
    ),
    (
        Flag::ANOMALY,
        "anomaly",
        "magnetic anomaly: |T| or the dip differs from the site reference by more than the tolerance, or the detector found one against the channel's own reference",
    ),
    (
        Flag::ANOMALY_CORRECTED,
        "anomaly_corrected",
        "the azimuth was corrected for a known stationary external anomaly",
    ),
    (
        Flag::GRAVITY,
        "gravity",
        "|g| differs from 1 g by more than the orientation stage's gravity_limit_g (a wrong calibration, a failed accelerometer), or from the site reference by more than the anomaly stage's tolerance (vibration, shock or accelerometer fault)",
    ),
    (
        Flag::GAP,
        "gap",
        "samples are missing before this one (time step beyond the gap factor, or a sequence jump)",
    ),
    (
        Flag::INVALID_INPUT,
        "invalid_input",
        "a reading needed for this sample is empty, NaN or infinite; the quantities it feeds are left empty",
    ),
    (
        Flag::TILT_RATE,
        "tilt_rate",
        "the tilt-rate alarm is active on the channel: |d tilt1/dt| or |d tilt2/dt| has exceeded the configured rate for the hold time",
    ),
    (
        Flag::EXTERNAL_MISSED,
        "external_missed",
        "an out-of-process stage did not answer in time (or answered wrongly): this sample passed it unchanged",
    ),
    (
        Flag::SATURATED,
        "saturated",
        "a raw reading is at or beyond its sensing element's configured full scale (health stage): the reading is treated as failed (`invalid_input` too) and the quantities it feeds are left empty",
    ),
    (
        Flag::STUCK,
        "stuck",
        "an axis has given the same raw reading `stuck_samples` times in a row or more (health stage): a frozen converter or link; the values are kept but suspect",
    ),
    (
        Flag::SPIKE,
        "spike",
        "a raw reading jumped more than `spike_sigmas` noise sigmas away from both its axis's last accepted reading and the median of its recent readings (health stage); the values are kept but suspect",
    ),
    (
        Flag::TIME_BACKWARDS,
        "time_backwards",
        "t_s is not after the channel's newest earlier sample (live: a clock stepped back or a sample out of order; `process` refuses such a file instead); the values are kept",
    ),
    (
        Flag::CHANNEL_APPEARED,
        "channel_appeared",
        "the first sample of a channel that was absent: not heard from since the run began although others were, or silent for the health stage's `vanish_periods` (an event `channel_vanished` came before)",
    ),
];

impl Flag {
    pub const NEAR_VERTICAL: Flag = Flag(1 << 0);
    pub const ANOMALY: Flag = Flag(1 << 1);
    pub const ANOMALY_CORRECTED: Flag = Flag(1 << 2);
    pub const GRAVITY: Flag = Flag(1 << 3);
    pub const GAP: Flag = Flag(1 << 4);
    pub const INVALID_INPUT: Flag = Flag(1 << 5);
    pub const TILT_RATE: Flag = Flag(1 << 6);
    pub const EXTERNAL_MISSED: Flag = Flag(1 << 7);
    pub const SATURATED: Flag = Flag(1 << 8);
    pub const STUCK: Flag = Flag(1 << 9);
    pub const SPIKE: Flag = Flag(1 << 10);
    pub const TIME_BACKWARDS: Flag = Flag(1 << 11);
    pub const CHANNEL_APPEARED: Flag = Flag(1 << 12);

    /// The sensor-health flags (issue: faults of a sensor or its link): a sample without
    /// any of them came from a healthy, continuous channel.
    pub const HEALTH_BITS: u32 = Flag::GAP.0
        | Flag::INVALID_INPUT.0
        | Flag::SATURATED.0
        | Flag::STUCK.0
        | Flag::SPIKE.0
        | Flag::TIME_BACKWARDS.0
        | Flag::CHANNEL_APPEARED.0;

    /// Samples a stage that learns from the data (a reference, a noise level) must not
    /// learn from: readings that are suspect though finite, or whose time is wrong. Failed
    /// readings are NaN and flagged `invalid_input`, which such a stage skips anyway.
    pub const SUSPECT_BITS: u32 =
        Flag::SATURATED.0 | Flag::STUCK.0 | Flag::SPIKE.0 | Flag::TIME_BACKWARDS.0;

    /// Samples that move no structural-monitoring decision (the `movement` stage's, and
    /// the Rerun sink's smoothing of them): failed, saturated, stuck or spiking readings,
    /// a time going back, a |g| that is wrong, a magnetic anomaly (docs/monitoring.md,
    /// "What is left out").
    pub const MONITORING_EXCLUDED_BITS: u32 = Flag::INVALID_INPUT.0
        | Flag::SATURATED.0
        | Flag::STUCK.0
        | Flag::SPIKE.0
        | Flag::TIME_BACKWARDS.0
        | Flag::GRAVITY.0
        | Flag::ANOMALY.0;

    /// Whether `bits` holds this flag.
    pub fn is_set(self, bits: u32) -> bool {
        bits & self.0 != 0
    }
}

/// The words of `bits`, in print order (for writers that log them one by one).
pub fn flag_words(bits: u32) -> impl Iterator<Item = &'static str> {
    FLAG_WORDS
        .iter()
        .filter(move |(flag, _, _)| flag.is_set(bits))
        .map(|(_, word, _)| *word)
}

/// Writes the words of `bits` joined by `|` (nothing when no flag is set).
pub fn write_flag_words(bits: u32, out: &mut String) {
    let mut first = true;
    for (flag, word, _) in FLAG_WORDS {
        if flag.is_set(bits) {
            if !first {
                out.push('|');
            }
            out.push_str(word);
            first = false;
        }
    }
}

/// Parses `|`-separated words back into bits; `None` on an unknown word.
pub fn parse_flag_words(text: &str) -> Option<u32> {
    let mut bits = 0;
    for word in text.split('|').filter(|w| !w.is_empty()) {
        let (flag, _, _) = FLAG_WORDS.iter().find(|(_, w, _)| *w == word)?;
        bits |= flag.0;
    }
    Some(bits)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_round_trip() {
        let bits = Flag::NEAR_VERTICAL.0 | Flag::GAP.0 | Flag::INVALID_INPUT.0;
        let mut s = String::new();
        write_flag_words(bits, &mut s);
        assert_eq!(s, "near_vertical|gap|invalid_input");
        assert_eq!(parse_flag_words(&s), Some(bits));
        assert_eq!(parse_flag_words(""), Some(0));
        assert_eq!(parse_flag_words("nonsense"), None);
    }

    #[test]
    fn health_words_and_masks() {
        let bits = Flag::GAP.0 | Flag::SPIKE.0 | Flag::CHANNEL_APPEARED.0;
        let mut s = String::new();
        write_flag_words(bits, &mut s);
        assert_eq!(s, "gap|spike|channel_appeared");
        assert_eq!(flag_words(bits).collect::<Vec<_>>().join("|"), s);
        assert_eq!(parse_flag_words(&s), Some(bits));
        // The bits that existed before the health flags keep their numbers (an interface).
        assert_eq!(Flag::INVALID_INPUT.0, 32);
        assert_eq!(Flag::EXTERNAL_MISSED.0, 128);
        assert_eq!(Flag::SATURATED.0, 256);
        assert_eq!(Flag::CHANNEL_APPEARED.0, 4096);
        assert_eq!(Flag::SUSPECT_BITS & !Flag::HEALTH_BITS, 0);
        assert_eq!(Flag::HEALTH_BITS & Flag::NEAR_VERTICAL.0, 0);
    }

    #[test]
    fn bits_are_distinct_and_in_order() {
        let mut all = 0;
        let mut last = 0;
        for (f, _, _) in FLAG_WORDS {
            assert_eq!(all & f.0, 0);
            // Print order is bit order, as every other reader (Python, C) will write it.
            assert!(f.0 > last);
            last = f.0;
            all |= f.0;
        }
    }
}
