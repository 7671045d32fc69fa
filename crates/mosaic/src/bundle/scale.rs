//! Which is wrong when the soundings and the tie points disagree on the scale.
//!
//! The adjustment's scale comes from two kinds of evidence: the soundings (each camera's measured range
//! to the bottom) and the tie points' triangulation from the navigation's baselines. A sounding the tie
//! points cannot explain is usually the sounding's fault — a beam that caught a boulder's top where no
//! feature sits reads short — and is dropped. But when *every* sounding disagrees with the adjustment by
//! the same factor, the soundings are not each wrong: the adjustment's scale is (a navigation whose
//! baselines are off, or a camera model that lets the bottom dome). Judging each sounding against the
//! adjustment alone then drops them all, and the scale floats free.
//!
//! So the soundings are judged against each other first: the median of modelled / measured range is the
//! factor the adjustment is off by, and a sounding is an outlier when it is off *that* consensus by more
//! than its σ allows. When the soundings agree among themselves, none of them is dropped for the
//! adjustment's error, and they pull the scale back in the next round. When they scatter (most of them
//! off any common factor), they are the wrong evidence, and each is judged against the adjustment as the
//! tie points describe it.

use super::echo::RangeObs;
use serde::{Deserialize, Serialize};
use types::stats::median;

/// Fewer soundings than this cannot outvote the tie points: each is judged against the adjustment.
const MIN_CONSENSUS: usize = 3;

/// What the soundings said of the adjustment's scale.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum ScaleVerdict {
    /// The adjustment and the soundings agree (within the soundings' σ).
    Agree,
    /// The soundings agree among themselves and the adjustment's scale was off: the soundings hold it.
    HeldBySoundings,
    /// The soundings scatter: off any common factor, they were judged one by one against the tie points.
    SoundingsScatter,
    /// Too few soundings to outvote the tie points: each was judged against the adjustment.
    TooFewSoundings,
    /// The soundings agree among themselves, and the tie points still hold the adjustment off them after
    /// they pulled: the images and the soundings cannot both be right with this camera model and these
    /// baselines (a focal length or a distortion that is not the camera's, or a navigation whose
    /// baselines are off). The scale is the compromise of the two, and says so.
    Conflict,
}

impl std::fmt::Display for ScaleCheck {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (n, ok, r) = (self.soundings, self.consistent, self.ratio);
        match self.verdict {
            ScaleVerdict::Agree => write!(f, "the tie points agree with {ok} of {n} soundings"),
            ScaleVerdict::HeldBySoundings => write!(
                f,
                "{ok} of {n} soundings agree among themselves and held the scale (the tie points alone had it {:+.1} %)",
                100.0 * (self.first_ratio - 1.0)
            ),
            ScaleVerdict::SoundingsScatter => write!(
                f,
                "the soundings scatter ({ok} of {n} agree on any common scale): the tie points and the navigation hold the scale"
            ),
            ScaleVerdict::TooFewSoundings => {
                write!(f, "{n} soundings, too few to check the tie points' scale")
            }
            ScaleVerdict::Conflict => write!(
                f,
                "CONFLICT: {ok} of {n} soundings agree among themselves, but the tie points hold the bottom {:+.1} %                  off them: the camera model (focal length, distortion) or the navigation's baselines are wrong",
                100.0 * (r - 1.0)
            ),
        }
    }
}

/// The scale check of the adjustment's last rounds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScaleCheck {
    /// Soundings judged.
    pub soundings: usize,
    /// Of them, those that agree with the soundings' common factor.
    pub consistent: usize,
    /// The adjustment's ranges over the measured ones (median) at the first check: how far the tie
    /// points alone had taken the scale, 1 = agreement.
    pub first_ratio: f64,
    /// The same at the last check, after the soundings held.
    pub ratio: f64,
    /// The verdict of the last check.
    pub verdict: ScaleVerdict,
}

impl ScaleCheck {
    /// This check, following an earlier one of the same adjustment (whose first ratio it keeps): when
    /// the soundings, agreeing among themselves, had already been held against the adjustment's scale
    /// and it is still off them, the two kinds of evidence conflict.
    pub fn after(self, earlier: Option<ScaleCheck>) -> Self {
        let Some(e) = earlier else { return self };
        let still_off = matches!(
            self.verdict,
            ScaleVerdict::HeldBySoundings | ScaleVerdict::Conflict
        );
        let held_before = matches!(e.verdict, ScaleVerdict::HeldBySoundings | ScaleVerdict::Conflict);
        Self {
            first_ratio: e.first_ratio,
            verdict: if still_off && held_before {
                ScaleVerdict::Conflict
            } else {
                self.verdict
            },
            ..self
        }
    }
}

/// The check of one round, and which soundings to drop.
pub(super) struct Judgement {
    /// Per sounding (in the order given): drop it.
    pub(super) outlier: Vec<bool>,
    /// The check.
    pub(super) summary: ScaleCheck,
}

/// Judges the soundings `ranges` against the adjustment's `modelled` ranges (same order); a sounding is
/// off when it is more than `k` of its σ from what it is compared with.
pub(super) fn judge(ranges: &[RangeObs], modelled: &[f64], k: f64) -> Judgement {
    let n = ranges.len();
    let mut ratios: Vec<f64> = ranges
        .iter()
        .zip(modelled)
        .map(|(r, m)| m / r.range.max(1e-9))
        .collect();
    let factor = median(&mut ratios).unwrap_or(1.0);
    let off = |lambda: f64| -> Vec<bool> {
        ranges
            .iter()
            .zip(modelled)
            .map(|(r, m)| (m - lambda * r.range).abs() > k * lambda * r.sigma)
            .collect()
    };
    let against_consensus = off(factor);
    let consistent = against_consensus.iter().filter(|o| !**o).count();
    let against_adjustment = off(1.0);
    let (outlier, verdict) = if n < MIN_CONSENSUS {
        (against_adjustment, ScaleVerdict::TooFewSoundings)
    } else if 2 * consistent <= n {
        (against_adjustment, ScaleVerdict::SoundingsScatter)
    } else if against_adjustment.iter().filter(|o| !**o).count() >= consistent {
        // The adjustment explains as many soundings as the best common factor does.
        (against_adjustment, ScaleVerdict::Agree)
    } else {
        (against_consensus, ScaleVerdict::HeldBySoundings)
    };
    Judgement {
        outlier,
        summary: ScaleCheck {
            soundings: n,
            consistent,
            first_ratio: factor,
            ratio: factor,
            verdict,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs(range: f64) -> RangeObs {
        RangeObs {
            cam: 0,
            point: 0,
            range,
            sigma: 0.02,
        }
    }

    #[test]
    fn a_scale_off_by_a_common_factor_keeps_every_sounding() {
        let ranges: Vec<RangeObs> = [2.0, 2.1, 1.9, 2.05, 2.2].map(obs).to_vec();
        let modelled: Vec<f64> = ranges.iter().map(|r| 2.1 * r.range).collect();
        let j = judge(&ranges, &modelled, 3.0);
        assert_eq!(j.summary.verdict, ScaleVerdict::HeldBySoundings);
        assert!(j.outlier.iter().all(|o| !o), "{:?}", j.outlier);
        assert!((j.summary.ratio - 2.1).abs() < 1e-9);
    }

    #[test]
    fn a_short_sounding_among_agreeing_ones_is_dropped() {
        let ranges: Vec<RangeObs> = [2.0, 2.1, 1.9, 2.05, 2.2].map(obs).to_vec();
        let mut modelled: Vec<f64> = ranges.iter().map(|r| r.range).collect();
        // The third beam caught a boulder top: it reads 0.3 m short of the bottom the tie points see.
        modelled[2] += 0.3;
        let j = judge(&ranges, &modelled, 3.0);
        assert_eq!(j.summary.verdict, ScaleVerdict::Agree);
        assert_eq!(j.outlier, [false, false, true, false, false]);
    }

    #[test]
    fn scattered_soundings_are_judged_against_the_tie_points() {
        let ranges: Vec<RangeObs> = [2.0, 2.0, 2.0, 2.0, 2.0].map(obs).to_vec();
        let modelled = [2.0, 2.6, 1.5, 2.9, 1.2];
        let j = judge(&ranges, &modelled, 3.0);
        assert_eq!(j.summary.verdict, ScaleVerdict::SoundingsScatter);
        assert_eq!(j.outlier, [false, true, true, true, true]);
    }

    #[test]
    fn soundings_still_off_after_they_pulled_are_a_conflict() {
        let ranges: Vec<RangeObs> = [2.0, 2.1, 1.9, 2.05, 2.2].map(obs).to_vec();
        let first = judge(
            &ranges,
            &ranges.iter().map(|r| 1.4 * r.range).collect::<Vec<_>>(),
            3.0,
        );
        let second = judge(
            &ranges,
            &ranges.iter().map(|r| 1.7 * r.range).collect::<Vec<_>>(),
            3.0,
        );
        let check = second.summary.after(Some(first.summary));
        assert_eq!(check.verdict, ScaleVerdict::Conflict);
        assert!((check.first_ratio - 1.4).abs() < 1e-9 && (check.ratio - 1.7).abs() < 1e-9);
        // Held and then agreeing is no conflict.
        let third = judge(&ranges, &ranges.iter().map(|r| r.range).collect::<Vec<_>>(), 3.0);
        assert_eq!(third.summary.after(Some(check)).verdict, ScaleVerdict::Agree);
    }

    #[test]
    fn two_soundings_cannot_outvote_the_tie_points() {
        let ranges: Vec<RangeObs> = [2.0, 2.0].map(obs).to_vec();
        let j = judge(&ranges, &[4.0, 4.0], 3.0);
        assert_eq!(j.summary.verdict, ScaleVerdict::TooFewSoundings);
        assert_eq!(j.outlier, [true, true]);
    }
}
