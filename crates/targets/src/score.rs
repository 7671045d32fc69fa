//! Scoring against the simulator's truth ([`evaluate`]) first removes the mosaic's absolute offset (it is
//! anchored by acoustic navigation, decimetres off, while shells are centimetres apart) by a consensus of
//! the strongest detections over a search radius bounded by the navigation's σ, then counts only the true
//! shells that lie inside the mosaic's coverage, eroded by a margin. The only freedom is one translation
//! for the whole mosaic and one per connected part of it (images that registration linked move
//! together; a part needs ten strong detections agreeing to get its own), so a mosaic whose geometry is
//! wrong inside a part scores badly.

use serde::{Deserialize, Serialize};

/// Detection quality against truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Score {
    /// Detections matched to a true shell.
    pub true_positives: usize,
    /// Detections with no true shell nearby.
    pub false_positives: usize,
    /// True shells not detected.
    pub false_negatives: usize,
    /// TP / (TP + FP).
    pub precision: f64,
    /// TP / (TP + FN).
    pub recall: f64,
}

/// One-to-one matches `(detection, truth, distance)` within `radius_m`, closest pairs first.
pub fn match_pairs(detected: &[[f64; 2]], truth: &[[f64; 2]], radius_m: f64) -> Vec<(usize, usize, f64)> {
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    // Grid hash of the truth so matching stays linear in the number of shells.
    let cell = radius_m.max(1e-6);
    let key = |p: &[f64; 2]| ((p[0] / cell).floor() as i64, (p[1] / cell).floor() as i64);
    let mut grid: std::collections::HashMap<(i64, i64), Vec<usize>> = std::collections::HashMap::new();
    for (j, t) in truth.iter().enumerate() {
        grid.entry(key(t)).or_default().push(j);
    }
    for (i, d) in detected.iter().enumerate() {
        let (kx, ky) = key(d);
        for gx in kx - 1..=kx + 1 {
            for gy in ky - 1..=ky + 1 {
                for &j in grid.get(&(gx, gy)).into_iter().flatten() {
                    let dist = (d[0] - truth[j][0]).hypot(d[1] - truth[j][1]);
                    if dist <= radius_m {
                        pairs.push((dist, i, j));
                    }
                }
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let (mut used_d, mut used_t) = (vec![false; detected.len()], vec![false; truth.len()]);
    let mut out = Vec::new();
    for (dist, i, j) in pairs {
        if !used_d[i] && !used_t[j] {
            used_d[i] = true;
            used_t[j] = true;
            out.push((i, j, dist));
        }
    }
    out
}

/// Matches detections to true positions one-to-one, closest pairs first, within `radius_m`.
pub fn score(detected: &[[f64; 2]], truth: &[[f64; 2]], radius_m: f64) -> Score {
    let tp = match_pairs(detected, truth, radius_m).len();
    let fp = detected.len() - tp;
    let fn_ = truth.len() - tp;
    let ratio = |a: usize, b: usize| {
        if a + b == 0 {
            1.0
        } else {
            a as f64 / (a + b) as f64
        }
    };
    Score {
        true_positives: tp,
        false_positives: fp,
        false_negatives: fn_,
        precision: ratio(tp, fp),
        recall: ratio(tp, fn_),
    }
}

/// The translation `o` that brings `detected + o` onto `truth` (both [north, east], m), with the number
/// of one-to-one matches within `match_radius_m` that support it.
///
/// Consensus in two stages: every pair closer than `search_radius_m` (bound it by the navigation's σ)
/// votes for its offset in bins of half the match radius; the few best 3 × 3 neighbourhoods are then
/// each refined by the median residual of their one-to-one matches, and the offset with the most matches
/// wins (ties: the smaller offset). A cluster of shells voting against another cluster makes a broad
/// histogram ridge but few one-to-one matches, so the second stage is what makes it robust; pass only
/// the strongest detections, so false ones do not outvote the true.
pub fn consensus_offset(
    detected: &[[f64; 2]],
    truth: &[[f64; 2]],
    search_radius_m: f64,
    match_radius_m: f64,
) -> Option<([f64; 2], usize)> {
    if detected.is_empty() || truth.is_empty() || !(search_radius_m > 0.0 && match_radius_m > 0.0) {
        return None;
    }
    let bin = (0.5 * match_radius_m).max(search_radius_m / 200.0);
    let half = (search_radius_m / bin).ceil() as i64;
    let side = (2 * half + 1) as usize;
    let mut votes = vec![0u32; side * side];
    let r2 = search_radius_m * search_radius_m;
    for d in detected {
        for t in truth {
            let (dn, de) = (t[0] - d[0], t[1] - d[1]);
            if dn * dn + de * de <= r2 {
                let (bn, be) = ((dn / bin).round() as i64 + half, (de / bin).round() as i64 + half);
                votes[bn as usize * side + be as usize] += 1;
            }
        }
    }
    let at = |n: i64, e: i64| -> u32 {
        if n < 0 || e < 0 || n >= side as i64 || e >= side as i64 {
            0
        } else {
            votes[n as usize * side + e as usize]
        }
    };
    let mut peaks: Vec<(u32, i64, i64)> = Vec::new();
    for n in 0..side as i64 {
        for e in 0..side as i64 {
            if at(n, e) == 0 {
                continue;
            }
            let s: u32 = (-1..=1)
                .flat_map(|a| (-1..=1).map(move |b| (a, b)))
                .map(|(a, b)| at(n + a, e + b))
                .sum();
            peaks.push((s, n, e));
        }
    }
    peaks.sort_by(|p, q| q.0.cmp(&p.0).then(p.1.cmp(&q.1)).then(p.2.cmp(&q.2)));
    let mut seeds: Vec<[f64; 2]> = Vec::new();
    for &(_, n, e) in &peaks {
        let o = [(n - half) as f64 * bin, (e - half) as f64 * bin];
        if seeds
            .iter()
            .all(|s| (s[0] - o[0]).hypot(s[1] - o[1]) > 2.0 * match_radius_m)
        {
            seeds.push(o);
        }
        if seeds.len() == 12 {
            break;
        }
    }
    let mut shifted = vec![[0.0; 2]; detected.len()];
    let mut best: Option<([f64; 2], usize)> = None;
    for seed in seeds {
        let mut o = seed;
        let mut support = 0;
        for _ in 0..5 {
            for (s, d) in shifted.iter_mut().zip(detected) {
                *s = [d[0] + o[0], d[1] + o[1]];
            }
            let pairs = match_pairs(&shifted, truth, match_radius_m);
            support = pairs.len();
            if pairs.is_empty() {
                break;
            }
            let median = |c: usize| {
                let mut r: Vec<f64> = pairs
                    .iter()
                    .map(|&(i, j, _)| truth[j][c] - shifted[i][c])
                    .collect();
                r.sort_by(f64::total_cmp);
                r[r.len() / 2]
            };
            let step = [median(0), median(1)];
            o = [o[0] + step[0], o[1] + step[1]];
            if step[0].hypot(step[1]) < 1e-4 {
                break;
            }
        }
        let better = match best {
            None => true,
            Some((b, n)) => support > n || (support == n && o[0].hypot(o[1]) < b[0].hypot(b[1])),
        };
        if better && o[0].hypot(o[1]) <= search_radius_m + match_radius_m {
            best = Some((o, support));
        }
    }
    best
}

/// How detections on a mosaic are scored against truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvaluationConfig {
    /// A detection within this distance of a true shell (after the offset) finds it, m.
    pub match_radius_m: f64,
    /// Largest georeference offset searched, m (about 3σ of the navigation).
    pub search_radius_m: f64,
    /// How many of the strongest detections vote for an offset.
    pub strongest: usize,
    /// Strong detections of a connected part of the mosaic (images linked by registration) that must
    /// agree on an offset of its own; a part with fewer takes the offset of the whole mosaic.
    pub min_component_support: usize,
}

impl Default for EvaluationConfig {
    fn default() -> Self {
        Self {
            match_radius_m: 0.015,
            search_radius_m: 1.0,
            strongest: 200,
            min_component_support: 10,
        }
    }
}

/// The georeference error of one connected part of the mosaic: one translation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ComponentOffset {
    /// The part (as numbered by the caller's `component`).
    pub component: usize,
    /// Added to this part's detections to bring them onto truth, [north, east] m.
    pub offset_m: [f64; 2],
    /// Strong detections that agree with it (one-to-one matches); 0 when the part took the whole
    /// mosaic's offset.
    pub support: usize,
    /// Detections of this part inside the coverage.
    pub detections: usize,
}

/// Detections against truth on the covered part of a mosaic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Precision and recall over the covered area.
    pub score: Score,
    /// The whole mosaic's offset: minus its georeference error.
    pub offset_m: [f64; 2],
    /// The offset of every connected part that has detections, most detections first.
    pub components: Vec<ComponentOffset>,
    /// True shells inside the coverage.
    pub truth_in_coverage: usize,
    /// Detections inside the coverage.
    pub detected_in_coverage: usize,
    /// RMS distance of matched detections from their shells after the offset, m (the mosaic's local
    /// geometric error at the shells).
    pub matched_rms_m: Option<f64>,
}

/// Scores `detected` ([north, east] on the mosaic, m, with a strength each: higher is surer) against
/// `truth`. `covered(p)` says whether a point of the mosaic (before the offset) is inside the area that
/// can be counted — the mosaic's coverage eroded by a margin; only truth that falls there after the
/// offset, and detections there, are scored. `component(p)` names the connected part of the mosaic a
/// covered point belongs to (images linked by registration move together; unlinked parts are each
/// placed by the navigation alone).
///
/// Few parameters, so the score cannot be flattered: one translation for the whole mosaic
/// ([`consensus_offset`] on the strongest detections), and one translation of its own for a connected
/// part whose strongest detections agree on it ([`EvaluationConfig::min_component_support`]); no
/// rotation, no scale, no piece that is not a part of the mosaic.
pub fn evaluate(
    detected: &[[f64; 2]],
    strength: &[f64],
    truth: &[[f64; 2]],
    cfg: &EvaluationConfig,
    covered: impl Fn([f64; 2]) -> bool,
    component: impl Fn([f64; 2]) -> usize,
) -> Evaluation {
    let inside: Vec<usize> = (0..detected.len()).filter(|&i| covered(detected[i])).collect();
    let strongest = |members: &[usize]| -> Vec<[f64; 2]> {
        let mut order = members.to_vec();
        order.sort_by(|&a, &b| {
            let (sa, sb) = (
                strength.get(a).copied().unwrap_or(0.0),
                strength.get(b).copied().unwrap_or(0.0),
            );
            sb.total_cmp(&sa).then(a.cmp(&b))
        });
        order
            .iter()
            .take(cfg.strongest.max(1))
            .map(|&i| detected[i])
            .collect()
    };
    let global = consensus_offset(
        &strongest(&inside),
        truth,
        cfg.search_radius_m,
        cfg.match_radius_m,
    )
    .filter(|&(_, n)| n >= 3)
    .map_or([0.0, 0.0], |(o, _)| o);
    let comp_of: Vec<usize> = inside.iter().map(|&i| component(detected[i])).collect();
    let mut members: std::collections::BTreeMap<usize, Vec<usize>> = std::collections::BTreeMap::new();
    for (&i, &c) in inside.iter().zip(&comp_of) {
        members.entry(c).or_default().push(i);
    }
    let mut components: Vec<ComponentOffset> = members
        .iter()
        .map(|(&c, m)| {
            let own = (m.len() >= cfg.min_component_support.max(3))
                .then(|| consensus_offset(&strongest(m), truth, cfg.search_radius_m, cfg.match_radius_m))
                .flatten()
                .filter(|&(_, n)| n >= cfg.min_component_support.max(3));
            ComponentOffset {
                component: c,
                offset_m: own.map_or(global, |o| o.0),
                support: own.map_or(0, |o| o.1),
                detections: m.len(),
            }
        })
        .collect();
    components.sort_by(|a, b| {
        b.detections
            .cmp(&a.detections)
            .then(a.component.cmp(&b.component))
    });
    let offset_of = |c: usize| {
        components
            .iter()
            .find(|k| k.component == c)
            .map_or(global, |k| k.offset_m)
    };
    let aligned: Vec<[f64; 2]> = inside
        .iter()
        .zip(&comp_of)
        .map(|(&i, &c)| {
            let o = offset_of(c);
            [detected[i][0] + o[0], detected[i][1] + o[1]]
        })
        .collect();
    // A true shell is in coverage when it falls, by some part's offset, on covered mosaic of that part
    // (parts without detections take the whole mosaic's offset).
    let truth_in: Vec<[f64; 2]> = truth
        .iter()
        .filter(|t| {
            let back = |o: [f64; 2]| [t[0] - o[0], t[1] - o[1]];
            let p = back(global);
            (covered(p) && offset_of(component(p)) == global)
                || components.iter().any(|k| {
                    let p = back(k.offset_m);
                    covered(p) && component(p) == k.component
                })
        })
        .copied()
        .collect();
    let pairs = match_pairs(&aligned, &truth_in, cfg.match_radius_m);
    let rms = (!pairs.is_empty())
        .then(|| (pairs.iter().map(|p| p.2 * p.2).sum::<f64>() / pairs.len() as f64).sqrt());
    Evaluation {
        score: score(&aligned, &truth_in, cfg.match_radius_m),
        offset_m: global,
        components,
        truth_in_coverage: truth_in.len(),
        detected_in_coverage: aligned.len(),
        matched_rms_m: rms,
    }
}

/// Which connected part of a mosaic a point belongs to: the part of the blended image whose centre is
/// nearest (the blend takes each pixel from the image it is most central in).
#[derive(Debug, Clone, PartialEq)]
pub struct ComponentMap {
    /// Image centres on the ground, [north, east] m.
    centres: Vec<[f64; 2]>,
    /// Part of each image.
    part: Vec<usize>,
}

impl ComponentMap {
    /// From the blended images' centres on the ground and their connected part (e.g. from
    /// [`mosaic::Registration::linked_parts`]).
    pub fn new(centres: Vec<[f64; 2]>, part: Vec<usize>) -> Self {
        Self { centres, part }
    }

    /// The part of point `p` ([north, east] m); 0 without images.
    pub fn at(&self, p: [f64; 2]) -> usize {
        self.centres
            .iter()
            .zip(&self.part)
            .map(|(c, &k)| ((c[0] - p[0]).powi(2) + (c[1] - p[1]).powi(2), k))
            .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)))
            .map_or(0, |(_, k)| k)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scoring_matches_one_to_one() {
        let truth = [[0.0, 0.0], [1.0, 0.0]];
        let det = [[0.005, 0.0], [0.006, 0.0], [3.0, 3.0]];
        let s = score(&det, &truth, 0.015);
        assert_eq!(
            (s.true_positives, s.false_positives, s.false_negatives),
            (1, 2, 1)
        );
        assert!((s.precision - 1.0 / 3.0).abs() < 1e-12 && (s.recall - 0.5).abs() < 1e-12);
    }

    #[test]
    fn the_offset_is_found_among_clustered_false_detections() {
        use rand::{RngExt, SeedableRng};
        // Colonies of shells 2–3 cm apart; the detector finds 70% of them, 3 mm off, and as many false
        // ones, themselves clustered like shells (dark rock texture): the case where a plain vote of
        // all pairs locks on a colony-to-colony offset.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let colony = |rng: &mut rand_chacha::ChaCha8Rng, n: usize| -> Vec<[f64; 2]> {
            let c = [rng.random_range(-2.0..2.0), rng.random_range(-1.0..1.0)];
            let mut pts: Vec<[f64; 2]> = Vec::new();
            while pts.len() < n {
                let p = [
                    c[0] + rng.random_range(-0.08..0.08),
                    c[1] + rng.random_range(-0.08..0.08),
                ];
                if pts.iter().all(|q| (q[0] - p[0]).hypot(q[1] - p[1]) > 0.02) {
                    pts.push(p);
                }
            }
            pts
        };
        let truth: Vec<[f64; 2]> = (0..6).flat_map(|_| colony(&mut rng, 30)).collect();
        let true_offset = [0.62, -0.41];
        let mut det: Vec<[f64; 2]> = Vec::new();
        for t in &truth {
            if rng.random::<f64>() < 0.7 {
                let (en, ee) = (rng.random_range(-0.003..0.003), rng.random_range(-0.003..0.003));
                det.push([t[0] - true_offset[0] + en, t[1] - true_offset[1] + ee]);
            }
        }
        let n_true = det.len();
        det.extend((0..5).flat_map(|_| colony(&mut rng, 26)));
        assert!(det.len() - n_true >= n_true / 2 + 10);
        let (o, support) = consensus_offset(&det, &truth, 1.0, 0.015).unwrap();
        assert!(
            (o[0] - true_offset[0]).hypot(o[1] - true_offset[1]) < 0.004,
            "{o:?} supported by {support}"
        );
        assert!(support >= n_true * 9 / 10, "{support} of {n_true}");
        // An offset beyond the search radius is not invented.
        let far: Vec<[f64; 2]> = truth.iter().map(|t| [t[0] + 3.0, t[1]]).collect();
        let got = consensus_offset(&far, &truth, 1.0, 0.015);
        // Colonies cross colonies at some offsets, by chance: a few matches, far fewer than the true
        // offset's.
        assert!(got.is_none_or(|(_, s)| s * 6 < det.len()), "{got:?}");
    }

    /// Shells on a randomly jittered 8 cm lattice over 2 × 1 m (north 0..2, east 0..1).
    fn lattice() -> Vec<[f64; 2]> {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut v = Vec::new();
        for i in 0..25 {
            for j in 0..13 {
                // Jittered so no offset but the true one lines the lattice up.
                v.push([
                    i as f64 * 0.08 + rng.random_range(-0.01..0.01),
                    j as f64 * 0.08 + rng.random_range(-0.01..0.01),
                ]);
            }
        }
        v
    }

    #[test]
    fn one_translation_per_linked_part_and_nothing_more() {
        let truth = lattice();
        // Two parts: north of 1 m off by (0.21, −0.13), south of it by (0.25, 0.3).
        let off = [[0.21, -0.13], [0.25, 0.3]];
        let det: Vec<[f64; 2]> = truth
            .iter()
            .map(|t| {
                let o = off[usize::from(t[0] < 1.0)];
                [t[0] - o[0], t[1] - o[1]]
            })
            .collect();
        let strength = vec![1.0; det.len()];
        // The parts as the mosaic sees them: by the detections' own (shifted) positions.
        let mosaic_part = |p: [f64; 2]| usize::from(p[0] < 0.77);
        let covered = |_: [f64; 2]| true;
        let cfg = EvaluationConfig::default();
        let ev = evaluate(&det, &strength, &truth, &cfg, covered, mosaic_part);
        assert_eq!(ev.components.len(), 2);
        for c in &ev.components {
            let want = off[c.component];
            assert!(
                (c.offset_m[0] - want[0]).hypot(c.offset_m[1] - want[1]) < 1e-6,
                "{c:?}"
            );
        }
        assert!(
            ev.score.recall > 0.95 && ev.score.precision > 0.95,
            "{:?}",
            ev.score
        );
        // Scored as one part, the same detections can only fit half the mosaic.
        let ev1 = evaluate(&det, &strength, &truth, &cfg, covered, |_| 0);
        assert_eq!(ev1.components.len(), 1);
        assert!(
            ev1.score.recall < 0.65 && ev1.score.precision < 0.65,
            "{:?}",
            ev1.score
        );
        // A rotated mosaic (a geometric error inside one part) is not absorbed: no rotation is fitted.
        let (sn, cs) = 0.05f64.sin_cos();
        let rotated: Vec<[f64; 2]> = truth
            .iter()
            .map(|t| [cs * t[0] - sn * t[1], sn * t[0] + cs * t[1]])
            .collect();
        let evr = evaluate(&rotated, &strength, &truth, &cfg, covered, |_| 0);
        assert!(evr.score.recall < 0.5, "{:?}", evr.score);
    }

    #[test]
    fn component_map_gives_the_part_of_the_nearest_centre() {
        let map = ComponentMap::new(vec![[0.0, 0.0], [1.0, 0.0]], vec![0, 3]);
        assert_eq!(map.at([0.2, 0.1]), 0);
        assert_eq!(map.at([0.8, -0.1]), 3);
    }
}
