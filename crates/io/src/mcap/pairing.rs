//! Pairing an image with the nearest points message by stamp (spec/io.md 3.5), and the
//! projection of the paired points with its drop reasons (3.6).

use crate::camera::{inside_image, Projection, Projector};

use super::tf::Extrinsic;

/// Fixed ambiguity margin, ns.
pub(crate) const MARGIN_NS: i64 = 10_000_000;

/// Stamps of the points messages, sorted by (stamp, log order).
pub(crate) struct StampIndex {
    /// (stamp, index into the points messages in log order)
    sorted: Vec<(i64, usize)>,
}

/// The pairing of one image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Pairing {
    /// Index (log order) of the paired points message.
    pub paired: Option<usize>,
    /// Stamp of the paired message minus the image stamp, ns.
    pub dt_ns: Option<i64>,
    /// Whether the pairing is stable under small stamp/tolerance changes.
    pub unambiguous: bool,
}

impl StampIndex {
    /// `stamps` in log order.
    pub fn new(stamps: &[i64]) -> StampIndex {
        let mut sorted: Vec<(i64, usize)> = stamps.iter().copied().zip(0..).collect();
        sorted.sort();
        StampIndex { sorted }
    }

    /// Pairs an image at `t_img` with tolerance `tau` ns.
    pub fn pair(&self, t_img: i64, tau: i64) -> Pairing {
        let wide = i128::from(tau) + i128::from(MARGIN_NS);
        let dist = |s: i64| (i128::from(s) - i128::from(t_img)).abs();
        let lo = self
            .sorted
            .partition_point(|&(s, _)| i128::from(s) < i128::from(t_img) - wide);
        let window: Vec<(i64, usize)> = self.sorted[lo..]
            .iter()
            .take_while(|&&(s, _)| i128::from(s) <= i128::from(t_img) + wide)
            .copied()
            .collect();
        // smallest |dt|, then earlier stamp, then first in log order: the sort order breaks
        // the last two ties
        let nearest = window
            .iter()
            .min_by_key(|&&(s, i)| (dist(s), s, i))
            .copied();
        match nearest {
            Some((s, i)) if dist(s) <= i128::from(tau) => Pairing {
                paired: Some(i),
                dt_ns: Some(s - t_img),
                unambiguous: dist(s) <= i128::from(tau) - i128::from(MARGIN_NS)
                    && window.len() == 1,
            },
            _ => Pairing {
                paired: None,
                dt_ns: None,
                unambiguous: window.is_empty(),
            },
        }
    }
}

/// Points dropped by spec/io.md 3.6, per reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplayDrops {
    /// A non-finite coordinate.
    pub nonfinite: usize,
    /// x = y = z = 0 (driver placeholder).
    pub zero: usize,
    /// Camera z <= 0.
    pub behind: usize,
    /// Beyond the distortion's fold radius.
    pub fold: usize,
    /// Projected outside the image.
    pub outside: usize,
}

impl ReplayDrops {
    /// All reasons together.
    pub fn total(&self) -> usize {
        self.nonfinite + self.zero + self.behind + self.fold + self.outside
    }
}

/// Projects the points of a message (in the points frame) into a `width` x `height` image;
/// returns the kept (u, v, depth) in message order and the drops.
pub(crate) fn project_points(
    points: &[[f64; 3]],
    extrinsic: &Extrinsic,
    projector: &Projector,
    width: usize,
    height: usize,
) -> (Vec<[f64; 3]>, ReplayDrops) {
    let mut kept = Vec::new();
    let mut drops = ReplayDrops::default();
    for &p in points {
        if p.iter().any(|c| !c.is_finite()) {
            drops.nonfinite += 1;
            continue;
        }
        if p == [0.0; 3] {
            drops.zero += 1;
            continue;
        }
        let pc = extrinsic.apply(p);
        match projector.project(pc) {
            Projection::Behind => drops.behind += 1,
            Projection::BeyondFold => drops.fold += 1,
            Projection::Pixel { u, v } if inside_image(u, v, width, height) => {
                kept.push([u, v, pc[2]])
            }
            Projection::Pixel { .. } => drops.outside += 1,
        }
    }
    (kept, drops)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Distortion, Intrinsics};

    const MS: i64 = 1_000_000;

    /// The rule of spec/io.md 3.5 written out over all messages, for comparison.
    fn naive(stamps: &[i64], t: i64, tau: i64) -> Pairing {
        let mut best: Option<usize> = None;
        for (i, &s) in stamps.iter().enumerate() {
            let better = match best {
                None => true,
                Some(b) => {
                    let (d, db) = ((s - t).abs(), (stamps[b] - t).abs());
                    d < db || (d == db && s < stamps[b])
                }
            };
            if better {
                best = Some(i);
            }
        }
        let near = stamps
            .iter()
            .filter(|&&s| (s - t).abs() <= tau + MARGIN_NS)
            .count();
        match best {
            Some(b) if (stamps[b] - t).abs() <= tau => Pairing {
                paired: Some(b),
                dt_ns: Some(stamps[b] - t),
                unambiguous: (stamps[b] - t).abs() <= tau - MARGIN_NS && near == 1,
            },
            _ => Pairing {
                paired: None,
                dt_ns: None,
                unambiguous: near == 0,
            },
        }
    }

    #[test]
    fn matches_the_naive_rule_on_the_fixture_cases_and_a_sweep() {
        // fixture frames: +12 ok; -28/+33 two; +45 near tolerance; -55.559 near miss;
        // -30/+30 exact tie (earlier wins); duplicates of one stamp (first in log order)
        let stamps = [
            12 * MS,
            1000 * MS - 28 * MS,
            1000 * MS + 33 * MS,
            2045 * MS,
            2_944_441_000,
            4000 * MS - 30 * MS,
            4000 * MS + 30 * MS,
            5000 * MS,
            5000 * MS,
        ];
        let index = StampIndex::new(&stamps);
        let p = index.pair(0, 50 * MS);
        assert_eq!(
            p,
            Pairing {
                paired: Some(0),
                dt_ns: Some(12 * MS),
                unambiguous: true
            }
        );
        assert_eq!(index.pair(1000 * MS, 50 * MS).paired, Some(1));
        assert!(!index.pair(1000 * MS, 50 * MS).unambiguous);
        assert!(!index.pair(2000 * MS, 50 * MS).unambiguous);
        let miss = index.pair(3000 * MS, 50 * MS);
        assert_eq!((miss.paired, miss.unambiguous), (None, false));
        assert_eq!(index.pair(4000 * MS, 50 * MS).dt_ns, Some(-30 * MS));
        assert_eq!(index.pair(5000 * MS, 50 * MS).paired, Some(7));
        for t in (-100..6100).step_by(7) {
            for tau in [0, 5 * MS, 50 * MS, 100 * MS] {
                assert_eq!(
                    index.pair(t * MS, tau),
                    naive(&stamps, t * MS, tau),
                    "t {t} tau {tau}"
                );
            }
        }
        assert!(StampIndex::new(&[]).pair(0, 50 * MS).unambiguous);
    }

    #[test]
    fn projection_drops_in_rule_order() {
        let intr = Intrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 50.0,
            cy: 40.0,
            skew: 0.0,
            width: 100,
            height: 80,
            distortion: Distortion::PlumbBob([-0.21, 0.045, 0.0, 0.0, -0.004]),
        };
        let projector = Projector::new(&intr);
        let ext = Extrinsic::new([0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0]).unwrap();
        let pts = [
            [0.0, 0.0, 1.0],      // kept at the centre, depth 2
            [f64::NAN, 0.0, 1.0], // nonfinite
            [0.0, 0.0, 0.0],      // zero (before the transform)
            [0.0, 0.0, -2.0],     // behind
            [10.0, 0.0, 1.0],     // r = 5: beyond the fold
            [1.4, 0.0, 1.0],      // r = 0.7: outside a 100 px image
        ];
        let (kept, drops) = project_points(&pts, &ext, &projector, 100, 80);
        assert_eq!(kept, vec![[50.0, 40.0, 2.0]]);
        assert_eq!(
            drops,
            ReplayDrops {
                nonfinite: 1,
                zero: 1,
                behind: 1,
                fold: 1,
                outside: 1
            }
        );
        assert_eq!(drops.total(), 5);
    }
}
