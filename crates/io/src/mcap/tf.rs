//! The extrinsic T_cam<-pts (spec/io.md 3.4): `--extrinsic`, or the tf tree of `/tf_static`
//! and `/tf` with lookup through the lowest common ancestor and interpolation of dynamic edges.

use std::collections::{BTreeMap, BTreeSet};
use std::str::FromStr;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

use super::error::Error;
use crate::ros::TransformStamped;

/// A rigid transform T_cam<-pts: p_cam = R p_pts + t.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Extrinsic {
    iso: Isometry3<f64>,
}

impl Extrinsic {
    /// From a translation (metres) and a quaternion (x, y, z, w), normalised here;
    /// None if the quaternion's norm is below 1e-6 or a value is not finite.
    pub fn new(translation: [f64; 3], rotation: [f64; 4]) -> Option<Extrinsic> {
        let iso = isometry(translation, rotation)?;
        Some(Extrinsic { iso })
    }

    /// Maps a point from the points frame to the camera frame.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let q = self.iso * nalgebra::Point3::new(p[0], p[1], p[2]);
        [q.x, q.y, q.z]
    }

    /// Translation (x, y, z).
    pub fn translation(&self) -> [f64; 3] {
        let t = self.iso.translation.vector;
        [t.x, t.y, t.z]
    }

    /// Unit quaternion (x, y, z, w).
    pub fn rotation(&self) -> [f64; 4] {
        let q = self.iso.rotation.quaternion();
        [q.i, q.j, q.k, q.w]
    }

    fn identity() -> Extrinsic {
        Extrinsic {
            iso: Isometry3::identity(),
        }
    }
}

impl FromStr for Extrinsic {
    type Err = Error;

    /// Parses `--extrinsic x,y,z,qx,qy,qz,qw` (spaces around the numbers allowed).
    fn from_str(s: &str) -> Result<Extrinsic, Error> {
        let usage = |why: String| {
            Error::Usage(format!(
                "--extrinsic {s:?}: {why}; expected x,y,z,qx,qy,qz,qw"
            ))
        };
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        if parts.len() != 7 {
            return Err(usage(format!("{} values", parts.len())));
        }
        let mut v = [0.0; 7];
        for (out, p) in v.iter_mut().zip(&parts) {
            *out = p
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| usage(format!("{p:?} is not a number")))?;
        }
        Extrinsic::new([v[0], v[1], v[2]], [v[3], v[4], v[5], v[6]])
            .ok_or_else(|| usage("quaternion norm below 1e-6".into()))
    }
}

/// The quaternion's norm when it is usable (finite, >= 1e-6).
fn usable_norm(q: [f64; 4]) -> Result<f64, f64> {
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if norm.is_finite() && norm >= 1e-6 {
        Ok(norm)
    } else {
        Err(norm)
    }
}

fn isometry(t: [f64; 3], q: [f64; 4]) -> Option<Isometry3<f64>> {
    if usable_norm(q).is_err() || t.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let rot = UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2]));
    Some(Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        rot,
    ))
}

/// Frame names lose one leading `/`.
pub(crate) fn frame_name(s: &str) -> &str {
    s.strip_prefix('/').unwrap_or(s)
}

/// One sample of a transform: translation and unit quaternion (x, y, z, w).
#[derive(Debug, Clone, Copy)]
struct Sample {
    t: [f64; 3],
    q: [f64; 4],
}

impl Sample {
    fn iso(&self) -> Isometry3<f64> {
        let rot = UnitQuaternion::from_quaternion(Quaternion::new(
            self.q[3], self.q[0], self.q[1], self.q[2],
        ));
        Isometry3::from_parts(Translation3::from(Vector3::from(self.t)), rot)
    }

    /// Linear translation, shortest-arc slerp (normalised lerp when nearly parallel).
    fn interpolate(a: Sample, b: Sample, s: f64) -> Sample {
        let t = [0, 1, 2].map(|i| a.t[i] + s * (b.t[i] - a.t[i]));
        let mut qb = b.q;
        let mut dot: f64 = (0..4).map(|i| a.q[i] * qb[i]).sum();
        if dot < 0.0 {
            qb = qb.map(|v| -v);
            dot = -dot;
        }
        let q = if dot > 0.9995 {
            let q = [0, 1, 2, 3].map(|i| a.q[i] + s * (qb[i] - a.q[i]));
            let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            q.map(|v| v / n)
        } else {
            let theta0 = dot.acos();
            let (wa, wb) = (((1.0 - s) * theta0).sin(), (s * theta0).sin());
            let q = [0, 1, 2, 3].map(|i| (a.q[i] * wa + qb[i] * wb) / theta0.sin());
            let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            q.map(|v| v / n)
        };
        Sample { t, q }
    }
}

/// An edge parent -> child.
#[derive(Debug, Clone)]
enum Edge {
    Static(Sample),
    /// Samples keyed by stamp (ns).
    Dynamic(BTreeMap<i64, Sample>),
}

/// The tf tree: one parent per child frame.
#[derive(Debug, Default, Clone)]
pub(crate) struct TfTree {
    /// child -> (parent, edge)
    edges: BTreeMap<String, (String, Edge)>,
}

impl TfTree {
    /// Adds the transforms of one TFMessage (in log order). Returns warnings for transforms
    /// ignored because of a degenerate quaternion.
    pub fn add(
        &mut self,
        transforms: &[TransformStamped],
        is_static: bool,
    ) -> Result<Vec<String>, Error> {
        let mut warnings = Vec::new();
        for tr in transforms {
            let parent = frame_name(&tr.header.frame_id).to_string();
            let child = frame_name(&tr.child_frame_id).to_string();
            let norm = match usable_norm(tr.rotation) {
                Ok(n) => n,
                Err(n) => {
                    warnings.push(format!(
                        "transform {parent} -> {child} at {} ignored: quaternion norm {n:e} < 1e-6",
                        tr.header.stamp_ns
                    ));
                    continue;
                }
            };
            let sample = Sample {
                t: tr.translation,
                q: tr.rotation.map(|v| v / norm),
            };
            let entry = self.edges.entry(child.clone());
            let (old_parent, edge) = entry.or_insert_with(|| {
                let edge = if is_static {
                    Edge::Static(sample)
                } else {
                    Edge::Dynamic(BTreeMap::new())
                };
                (parent.clone(), edge)
            });
            if *old_parent != parent {
                return Err(Error::TwoParents {
                    child,
                    first: old_parent.clone(),
                    second: parent,
                });
            }
            match (edge, is_static) {
                (Edge::Static(s), true) => *s = sample,
                (Edge::Dynamic(samples), false) => {
                    samples.insert(tr.header.stamp_ns, sample);
                }
                // the same edge on both topics: the static one holds at all times
                (Edge::Static(_), false) => {}
                (e @ Edge::Dynamic(_), true) => *e = Edge::Static(sample),
            }
        }
        Ok(warnings)
    }

    /// The chain [frame, parent, grandparent, ...] up to the root (cycles cut).
    fn chain<'a>(&'a self, frame: &'a str) -> Vec<&'a str> {
        let mut out = vec![frame];
        let mut seen = BTreeSet::from([frame]);
        let mut cur = frame;
        while let Some((parent, _)) = self.edges.get(cur) {
            if !seen.insert(parent.as_str()) {
                break;
            }
            out.push(parent);
            cur = parent;
        }
        out
    }

    fn known(&self, frame: &str) -> bool {
        self.edges.contains_key(frame) || self.edges.values().any(|(p, _)| p == frame)
    }

    /// The lowest common ancestor of the two frames, if both are in the tree and connected.
    fn ancestor<'a>(&'a self, cam: &'a str, pts: &'a str) -> Option<&'a str> {
        if cam == pts {
            return Some(cam);
        }
        if !self.known(cam) || !self.known(pts) {
            return None;
        }
        let pts_chain = self.chain(pts);
        self.chain(cam).into_iter().find(|f| pts_chain.contains(f))
    }

    /// Checks before processing that the two frames are connected; the error lists the
    /// frames and edges (spec/io.md 3.4).
    pub fn check(&self, cam: &str, pts: &str) -> Result<(), Error> {
        if self.ancestor(cam, pts).is_some() {
            return Ok(());
        }
        let mut frames = BTreeSet::new();
        for (child, (parent, _)) in &self.edges {
            frames.insert(child.as_str());
            frames.insert(parent.as_str());
        }
        let list = |v: Vec<String>| {
            if v.is_empty() {
                "(none)".to_string()
            } else {
                v.join(", ")
            }
        };
        let frames = list(frames.into_iter().map(String::from).collect());
        let edges = list(
            self.edges
                .iter()
                .map(|(child, (parent, e))| {
                    let kind = if matches!(e, Edge::Static(_)) {
                        "static"
                    } else {
                        "dynamic"
                    };
                    format!("{parent} -> {child} ({kind})")
                })
                .collect(),
        );
        Err(Error::NoTransform(format!(
            "no transform from {pts} to {cam} in /tf_static or /tf;\nframes known: {frames}\n\
             edges: {edges}\ngive the extrinsic with --extrinsic x,y,z,qx,qy,qz,qw \
             (points frame -> camera frame)"
        )))
    }

    /// T_parent<-child of the edge above `child` at time `t`.
    fn edge_at(&self, child: &str, t: i64, tolerance_ns: i64) -> Result<Isometry3<f64>, String> {
        let Some((parent, edge)) = self.edges.get(child) else {
            return Err(format!("no edge above {child}"));
        };
        let samples = match edge {
            Edge::Static(s) => return Ok(s.iso()),
            Edge::Dynamic(samples) => samples,
        };
        let before = samples.range(..=t).next_back();
        let after = samples.range(t..).next();
        let sample = match (before, after) {
            (Some((&ta, a)), Some((&tb, b))) => {
                if ta == tb {
                    *a
                } else {
                    let s = (t - ta) as f64 / (tb - ta) as f64;
                    Sample::interpolate(*a, *b, s)
                }
            }
            (Some((&te, s)), None) | (None, Some((&te, s))) => {
                if (i128::from(t) - i128::from(te)).abs() <= i128::from(tolerance_ns) {
                    *s
                } else {
                    let (first, last) = match (samples.keys().next(), samples.keys().next_back()) {
                        (Some(f), Some(l)) => (*f, *l),
                        _ => (te, te),
                    };
                    return Err(format!(
                        "no transform {parent} -> {child} at {t}: samples cover {first} to {last}, \
                         beyond the tf tolerance"
                    ));
                }
            }
            (None, None) => return Err(format!("no samples of {parent} -> {child}")),
        };
        Ok(sample.iso())
    }

    /// T_ancestor<-frame at time t: the product of the edges from `frame` up to `ancestor`.
    fn up_to(
        &self,
        frame: &str,
        ancestor: &str,
        t: i64,
        tol: i64,
    ) -> Result<Isometry3<f64>, String> {
        let mut out = Isometry3::identity();
        for child in self.chain(frame).into_iter().take_while(|f| *f != ancestor) {
            out = self.edge_at(child, t, tol)? * out;
        }
        Ok(out)
    }

    /// T_cam<-pts at time `t`; Err is the frame's `tf_error` text.
    pub fn lookup(
        &self,
        cam: &str,
        pts: &str,
        t: i64,
        tolerance_ns: i64,
    ) -> Result<Extrinsic, String> {
        if cam == pts {
            return Ok(Extrinsic::identity());
        }
        let a = self
            .ancestor(cam, pts)
            .ok_or_else(|| format!("no transform from {pts} to {cam}"))?;
        let a_cam = self.up_to(cam, a, t, tolerance_ns)?;
        let a_pts = self.up_to(pts, a, t, tolerance_ns)?;
        Ok(Extrinsic {
            iso: a_cam.inverse() * a_pts,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros::Header;

    fn tr(parent: &str, child: &str, stamp: i64, t: [f64; 3], q: [f64; 4]) -> TransformStamped {
        TransformStamped {
            header: Header {
                stamp_ns: stamp,
                frame_id: parent.into(),
            },
            child_frame_id: child.into(),
            translation: t,
            rotation: q,
        }
    }

    const ID: [f64; 4] = [0.0, 0.0, 0.0, 1.0];

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        (0..3).all(|i| (a[i] - b[i]).abs() < 1e-12)
    }

    #[test]
    fn extrinsic_parsing() {
        let e: Extrinsic = " 1, 2 ,3, 0, 0, 0, 2 ".parse().unwrap();
        assert_eq!(e.rotation(), [0.0, 0.0, 0.0, 1.0]);
        assert_eq!(e.apply([1.0, 1.0, 1.0]), [2.0, 3.0, 4.0]);
        for bad in [
            "1,2,3,0,0,0",
            "1,2,3,0,0,0,1,5",
            "1,2,x,0,0,0,1",
            "1,2,3,0,0,0,0",
            "1,2,3,0,0,0,nan",
            "",
        ] {
            let e = bad.parse::<Extrinsic>().unwrap_err();
            assert_eq!(e.exit_code(), 2, "{bad}");
        }
    }

    #[test]
    fn chain_through_an_intermediate_frame_below_a_moving_root() {
        // yaw 90 deg about z: q = (0, 0, sin 45, cos 45)
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let mut tree = TfTree::default();
        tree.add(
            &[tr("/base", "mount", 0, [1.0, 0.0, 0.0], [0.0, 0.0, s, s])],
            true,
        )
        .unwrap();
        tree.add(&[tr("mount", "cam", 0, [0.0, 2.0, 0.0], ID)], true)
            .unwrap();
        tree.add(&[tr("base", "radar", 0, [0.0, 0.0, 3.0], ID)], true)
            .unwrap();
        // a moving odom -> base with one sample far away: never evaluated
        tree.add(&[tr("odom", "base", 10, [5.0, 5.0, 5.0], ID)], false)
            .unwrap();
        let e = tree.lookup("cam", "radar", 1_000_000_000_000, 0).unwrap();
        // radar origin in base = (0,0,3); base <- cam: p_base = R(p_mount') ... check by inverse
        // p_base(cam origin) = (1,0,0) + R*(0,2,0) = (1-2, 0, 0) = (-1, 0, 0)
        // radar origin (0,0,3) in cam: R^-1 ((0,0,3) - (-1,0,0)) = R^-1 (1,0,3) = (0,-1,3)
        assert!(
            close(e.apply([0.0; 3]), [0.0, -1.0, 3.0]),
            "{:?}",
            e.apply([0.0; 3])
        );
        assert!(
            tree.lookup("cam", "cam", 0, 0)
                .unwrap()
                .apply([1.0, 2.0, 3.0])
                == [1.0, 2.0, 3.0]
        );
        assert!(tree.check("cam", "radar").is_ok());
    }

    #[test]
    fn dynamic_edges_interpolate_and_respect_the_tolerance() {
        let mut tree = TfTree::default();
        let s = std::f64::consts::FRAC_1_SQRT_2;
        tree.add(&[tr("world", "cam", 0, [0.0; 3], ID)], true)
            .unwrap();
        tree.add(&[tr("world", "radar", 100, [0.0, 0.0, 0.0], ID)], false)
            .unwrap();
        tree.add(
            &[tr("world", "radar", 200, [2.0, 0.0, 0.0], [0.0, 0.0, s, s])],
            false,
        )
        .unwrap();
        let e = tree.lookup("cam", "radar", 150, 0).unwrap();
        assert!(close(e.translation(), [1.0, 0.0, 0.0]));
        // halfway slerp of 0 and 90 deg: 45 deg
        let half = (std::f64::consts::PI / 8.0).sin();
        assert!((e.rotation()[2] - half).abs() < 1e-12, "{:?}", e.rotation());
        assert!(close(
            tree.lookup("cam", "radar", 200, 0).unwrap().translation(),
            [2.0, 0.0, 0.0]
        ));
        assert!(close(
            tree.lookup("cam", "radar", 250, 50).unwrap().translation(),
            [2.0, 0.0, 0.0]
        ));
        let err = tree.lookup("cam", "radar", 251, 50).unwrap_err();
        assert!(err.contains("world -> radar"), "{err}");
        assert!(tree.lookup("cam", "radar", 49, 50).is_err());
        // same stamp again: the later one wins
        tree.add(&[tr("world", "radar", 200, [4.0, 0.0, 0.0], ID)], false)
            .unwrap();
        assert!(close(
            tree.lookup("cam", "radar", 200, 0).unwrap().translation(),
            [4.0, 0.0, 0.0]
        ));
    }

    #[test]
    fn shortest_arc_and_degenerate_quaternions() {
        let a = Sample { t: [0.0; 3], q: ID };
        let b = Sample {
            t: [0.0; 3],
            q: [0.0, 0.0, 0.0, -1.0],
        };
        let m = Sample::interpolate(a, b, 0.5);
        assert!((m.q[3].abs() - 1.0).abs() < 1e-12);
        let mut tree = TfTree::default();
        let w = tree
            .add(&[tr("a", "b", 0, [0.0; 3], [0.0; 4])], true)
            .unwrap();
        assert_eq!(w.len(), 1);
        assert!(tree.edges.is_empty());
    }

    #[test]
    fn errors_list_frames_and_edges() {
        let mut tree = TfTree::default();
        tree.add(&[tr("odom", "base_link", 0, [0.0; 3], ID)], false)
            .unwrap();
        tree.add(&[tr("base_link", "camera_link", 0, [0.0; 3], ID)], true)
            .unwrap();
        let e = tree
            .check("camera_link", "radar_link")
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "no transform from radar_link to camera_link in /tf_static or /tf;\n\
             frames known: base_link, camera_link, odom\n\
             edges: odom -> base_link (dynamic), base_link -> camera_link (static)\n\
             give the extrinsic with --extrinsic x,y,z,qx,qy,qz,qw (points frame -> camera frame)"
        );
        let e = tree
            .add(&[tr("map", "base_link", 0, [0.0; 3], ID)], true)
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "tf tree: frame base_link has two parents, odom and map"
        );
        // a cycle does not hang
        let mut cyc = TfTree::default();
        cyc.add(
            &[tr("a", "b", 0, [0.0; 3], ID), tr("b", "a", 0, [0.0; 3], ID)],
            true,
        )
        .unwrap();
        assert!(cyc.check("a", "c").is_err());
    }
}
