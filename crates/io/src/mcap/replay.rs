//! `dcomplete replay`'s reading side (spec/io.md 2 and 3.2-3.6): pass 1 at
//! [`McapReplay::open`] (topics, camera_infos, points messages, tf tree), pass 2 in
//! [`McapReplay::frames`] (one decoded, paired and projected frame per image message).

use std::collections::{BTreeSet, HashMap};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use super::container::{Container, MessageRef};
use super::error::Error;
use super::pairing::{project_points, ReplayDrops, StampIndex};
use super::select::{select, typed, Role, Typed};
use super::tf::{frame_name, Extrinsic, TfTree};
use crate::camera::{Distortion, Intrinsics, Projector};
use crate::image::DecodedImage;
use crate::ros::{
    self, CameraInfo, DecodeError, Header, MessageKind, PointCloud, RegionOfInterest,
};

/// Replay options (spec/io.md 3.1); `Default` gives the spec defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayOptions {
    /// `--image-topic`.
    pub image_topic: Option<String>,
    /// `--points-topic`.
    pub points_topic: Option<String>,
    /// `--camera-info-topic`.
    pub camera_info_topic: Option<String>,
    /// `--max-dt`, seconds (default 0.05).
    pub max_dt: f64,
    /// `--tf-tolerance`, seconds (default 0.1).
    pub tf_tolerance: f64,
    /// `--extrinsic`: T_cam<-pts given directly (the tf topics are then not read).
    pub extrinsic: Option<Extrinsic>,
    /// `--intrinsics`: replaces camera_info entirely.
    pub intrinsics: Option<Intrinsics>,
    /// `--camera-model rectified`: intrinsics from P, no distortion.
    pub rectified: bool,
    /// `--skip-bad`: messages that do not decode become warnings.
    pub skip_bad: bool,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        ReplayOptions {
            image_topic: None,
            points_topic: None,
            camera_info_topic: None,
            max_dt: 0.05,
            tf_tolerance: 0.1,
            extrinsic: None,
            intrinsics: None,
            rectified: false,
            skip_bad: false,
        }
    }
}

/// One camera frame of the log, ready for the per-frame pipeline.
#[derive(Debug, Clone)]
pub struct ReplayFrame {
    /// Output name: `<stamp_ns>`, or `<stamp_ns>-k` for the k-th repeat of a stamp.
    pub stem: String,
    /// Image stamp (header stamp, or the log time when the header stamp is 0), ns.
    pub stamp_ns: i64,
    /// MCAP log time of the image message, ns.
    pub log_time_ns: i64,
    /// MCAP publish time of the image message, ns.
    pub publish_time_ns: i64,
    /// The image message's header as stored (for `--out-mcap`).
    pub header: Header,
    /// The decoded image.
    pub image: DecodedImage,
    /// Intrinsics at the image's resolution (spec/io.md 2.9).
    pub intrinsics: Intrinsics,
    /// Kept points (u, v, depth), message order (spec/io.md 3.6).
    pub points: Vec<[f64; 3]>,
    /// Points in the paired message (0 if none).
    pub points_in: usize,
    /// Points dropped by 3.6, per reason.
    pub dropped: ReplayDrops,
    /// Stamp of the paired points message.
    pub radar_stamp_ns: Option<i64>,
    /// (t_radar - t_img) / 10^6.
    pub dt_ms: Option<f64>,
    /// spec/io.md 3.5.
    pub pairing_unambiguous: bool,
    /// Why the tf lookup failed for this frame (the frame then has no points).
    pub tf_error: Option<String>,
    /// The `/dcomplete/camera_info` message for this frame (width/height = the image's).
    pub depth_camera_info: CameraInfo,
}

/// Topic, schema and decoding of one selected channel.
#[derive(Debug, Clone)]
pub(crate) struct Selected {
    pub typed: Typed,
    pub topic: String,
    pub schema: String,
}

/// A log opened for replay: pass 1 done.
pub struct McapReplay {
    log: Container,
    opts: ReplayOptions,
    image: Selected,
    points: Selected,
    camera_info: Option<Selected>,
    /// camera_infos sorted by (stamp, log order)
    infos: Vec<CameraInfo>,
    /// their stamps
    info_stamps: Vec<i64>,
    /// points messages in log order, stamps resolved
    clouds: Vec<(i64, PointCloud)>,
    stamps: StampIndex,
    tf: TfTree,
    warnings: Mutex<Vec<String>>,
    warned: Mutex<BTreeSet<String>>,
    skipped: AtomicUsize,
    /// The projector of the last intrinsics used (the fold radius is computed once per camera).
    projector: Mutex<Option<(Intrinsics, Projector)>>,
}

impl McapReplay {
    /// Opens `path` and runs pass 1: container, topic selection, camera_infos, points and
    /// (without `--extrinsic`) the tf tree, with the checks that stop a run before processing.
    pub fn open(path: &Path, opts: ReplayOptions) -> Result<McapReplay, Error> {
        let log = Container::open(path, opts.skip_bad)?;
        let selected =
            |role, topic: Option<&str>, image: Option<&str>| -> Result<Option<Selected>, Error> {
                Ok(select(&log, role, topic, image)?.map(|t| Selected {
                    topic: log.channels[&t.channel_id].topic.clone(),
                    schema: log.channels[&t.channel_id].schema_name.clone(),
                    typed: t,
                }))
            };
        let missing =
            |what: &str| Error::Selection(format!("no {what} topic in {}", path.display()));
        let image = selected(Role::Image, opts.image_topic.as_deref(), None)?
            .ok_or_else(|| missing("image"))?;
        let points = selected(Role::Points, opts.points_topic.as_deref(), None)?
            .ok_or_else(|| missing("points"))?;
        let camera_info = if opts.intrinsics.is_some() && opts.camera_info_topic.is_none() {
            None
        } else {
            let c = selected(
                Role::CameraInfo,
                opts.camera_info_topic.as_deref(),
                Some(&image.topic),
            )?;
            if c.is_none() {
                return Err(Error::Selection(format!(
                    "no camera_info topic in {}; give the intrinsics with --intrinsics",
                    path.display()
                )));
            }
            c
        };
        let warnings = Mutex::new(log.warnings.clone());
        let mut replay = McapReplay {
            log,
            opts,
            image,
            points,
            camera_info,
            infos: Vec::new(),
            info_stamps: Vec::new(),
            clouds: Vec::new(),
            stamps: StampIndex::new(&[]),
            tf: TfTree::default(),
            warnings,
            warned: Mutex::new(BTreeSet::new()),
            skipped: AtomicUsize::new(0),
            projector: Mutex::new(None),
        };
        replay
            .skipped
            .store(replay.log.skipped_chunks, Ordering::Relaxed);
        replay.read_pass1()?;
        replay.check_frames()?;
        Ok(replay)
    }

    /// Decodes the messages of a selected channel; with `--skip-bad` a bad one is a warning.
    fn decode_all<T>(
        &self,
        sel: &Selected,
        decode: impl Fn(&[u8]) -> Result<T, DecodeError>,
    ) -> Result<Vec<(MessageRef, T)>, Error> {
        let mut out = Vec::new();
        for m in self.log.messages_of(sel.typed.channel_id) {
            match self.decode_one(m, sel, &decode) {
                Ok((v, _)) => out.push((*m, v)),
                Err(e) => self.bad_message(e)?,
            }
        }
        Ok(out)
    }

    /// With `--skip-bad` a bad message (or damaged chunk) is counted and warned about,
    /// without it the error stands.
    fn bad_message(&self, e: Error) -> Result<(), Error> {
        if !self.opts.skip_bad || !matches!(e, Error::Decode { .. } | Error::Container { .. }) {
            return Err(e);
        }
        self.skipped.fetch_add(1, Ordering::Relaxed);
        match e {
            // one warning per damaged chunk, not per message in it
            Error::Container { .. } => {
                let text = format!("skipped: {e}");
                self.warn_once(text.clone(), || text);
            }
            _ => self.warn(format!("skipped: {e}")),
        }
        Ok(())
    }

    /// Decodes one message; returns the value and the publish time.
    fn decode_one<T>(
        &self,
        m: &MessageRef,
        sel: &Selected,
        decode: impl FnOnce(&[u8]) -> Result<T, DecodeError>,
    ) -> Result<(T, u64), Error> {
        let (decoded, publish) = self
            .log
            .with_message(m, |rec| (decode(rec.data), rec.publish_time))?;
        decoded
            .map(|v| (v, publish))
            .map_err(|reason| Error::Decode {
                topic: sel.topic.clone(),
                schema: sel.schema.clone(),
                log_time: m.log_time,
                location: m.location,
                reason: Box::new(reason),
            })
    }

    fn warn(&self, w: String) {
        self.warnings
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(w);
    }

    /// Warns once per `key`.
    fn warn_once(&self, key: String, w: impl FnOnce() -> String) {
        if self
            .warned
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(key)
        {
            self.warn(w());
        }
    }

    /// Header stamp, or the log time when it is 0 (warning once per topic).
    fn stamp(&self, header_stamp: i64, log_time: u64, topic: &str) -> i64 {
        if header_stamp != 0 {
            return header_stamp;
        }
        self.warn_once(format!("stamp0 {topic}"), || {
            format!("{topic}: header stamp 0, using the MCAP log time instead")
        });
        log_time as i64
    }

    fn read_pass1(&mut self) -> Result<(), Error> {
        if let Some(sel) = self.camera_info.clone() {
            let wire = sel.typed.wire;
            let infos = self.decode_all(&sel, |d| ros::decode_camera_info(d, wire))?;
            let mut infos: Vec<(i64, CameraInfo)> = infos
                .into_iter()
                .map(|(m, info)| {
                    (
                        self.stamp(info.header.stamp_ns, m.log_time, &sel.topic),
                        info,
                    )
                })
                .collect();
            infos.sort_by_key(|i| i.0); // stable: log order among equal stamps
            (self.info_stamps, self.infos) = infos.into_iter().unzip();
        }
        let sel = self.points.clone();
        let wire = sel.typed.wire;
        let kind = sel.typed.kind;
        let clouds = self.decode_all(&sel, |d| match kind {
            MessageKind::PointCloud => ros::decode_point_cloud(d, wire),
            _ => ros::decode_point_cloud2(d, wire),
        })?;
        self.clouds = clouds
            .into_iter()
            .map(|(m, c)| (self.stamp(c.header.stamp_ns, m.log_time, &sel.topic), c))
            .collect();
        self.stamps = StampIndex::new(&self.clouds.iter().map(|c| c.0).collect::<Vec<_>>());
        if self.opts.extrinsic.is_none() {
            self.read_tf()?;
        }
        Ok(())
    }

    /// The tf tree from `/tf_static` and `/tf`, in log order.
    fn read_tf(&mut self) -> Result<(), Error> {
        let tf_channels: HashMap<u16, (Selected, bool)> = self
            .log
            .channels
            .values()
            .filter(|ch| ch.topic == "/tf_static" || ch.topic == "/tf")
            .filter_map(|ch| {
                let t = typed(ch).filter(|t| t.kind == MessageKind::TfMessage)?;
                let sel = Selected {
                    typed: t,
                    topic: ch.topic.clone(),
                    schema: ch.schema_name.clone(),
                };
                Some((ch.id, (sel, ch.topic == "/tf_static")))
            })
            .collect();
        let mut tree = TfTree::default();
        for m in self
            .log
            .messages
            .iter()
            .filter(|m| tf_channels.contains_key(&m.channel_id))
        {
            let (sel, is_static) = &tf_channels[&m.channel_id];
            let wire = sel.typed.wire;
            match self.decode_one(m, sel, |d| ros::decode_tf_message(d, wire)) {
                Ok((tf, _)) => {
                    for w in tree.add(&tf.transforms, *is_static)? {
                        self.warn(format!("{}: {w}", sel.topic));
                    }
                }
                Err(e) => self.bad_message(e)?,
            }
        }
        self.tf = tree;
        Ok(())
    }

    /// Checks before processing: a camera frame is known and (through tf) connected to the
    /// points frame.
    fn check_frames(&self) -> Result<(), Error> {
        if self.opts.extrinsic.is_some() {
            return Ok(());
        }
        let Some(first) = self.log.messages_of(self.image.typed.channel_id).next() else {
            return Ok(());
        };
        let wire = self.image.typed.wire;
        let header = match self.decode_one(first, &self.image, |d| ros::decode_header(d, wire)) {
            Ok((h, _)) => h,
            // a bad first image fails as a frame (or is skipped) in pass 2
            Err(_) => return Ok(()),
        };
        let info_frame = self.infos.first().map(|i| i.header.frame_id.as_str());
        let cam = self
            .camera_frame(&header.frame_id, info_frame)
            .ok_or_else(|| {
                Error::MissingFrame(format!(
                    "{}: the images on {} have no frame_id (nor does the camera_info); \
                 give the extrinsic with --extrinsic x,y,z,qx,qy,qz,qw",
                    self.log.path().display(),
                    self.image.topic
                ))
            })?;
        if let Some((_, cloud)) = self.clouds.first() {
            self.tf.check(cam, frame_name(&cloud.header.frame_id))?;
        }
        Ok(())
    }

    /// The camera frame: the image's frame_id, else the camera_info's.
    fn camera_frame<'a>(&self, image: &'a str, info: Option<&'a str>) -> Option<&'a str> {
        [Some(image), info]
            .into_iter()
            .flatten()
            .map(frame_name)
            .find(|f| !f.is_empty())
    }

    /// The selected image topic.
    pub fn image_topic(&self) -> &str {
        &self.image.topic
    }

    /// The selected points topic.
    pub fn points_topic(&self) -> &str {
        &self.points.topic
    }

    /// The selected camera_info topic (None with `--intrinsics`).
    pub fn camera_info_topic(&self) -> Option<&str> {
        self.camera_info.as_ref().map(|c| c.topic.as_str())
    }

    /// Number of image messages (frames pass 2 yields).
    pub fn frame_count(&self) -> usize {
        self.log.messages_of(self.image.typed.channel_id).count()
    }

    /// Log times (ns) of the image messages, in the order [`frames`](Self::frames) yields
    /// them: names a frame whose message failed to decode.
    pub fn image_log_times(&self) -> impl Iterator<Item = i64> + '_ {
        self.log
            .messages_of(self.image.typed.channel_id)
            .map(|m| m.log_time as i64)
    }

    /// First and last message log time (summary statistics, else the messages read), ns.
    pub fn time_span(&self) -> (i64, i64) {
        let (a, b) = self.log.stats_span.unwrap_or_else(|| {
            let times = self.log.messages.iter().map(|m| m.log_time);
            (times.clone().min().unwrap_or(0), times.max().unwrap_or(0))
        });
        (a as i64, b as i64)
    }

    /// Whether the file was read through its indexes (false: streamed from the start).
    pub fn indexed(&self) -> bool {
        self.log.indexed
    }

    /// Messages and chunks skipped so far under `--skip-bad`.
    pub fn skipped_messages(&self) -> usize {
        self.skipped.load(Ordering::Relaxed)
    }

    /// Warnings collected since the last call (container, pass 1, and frames so far).
    pub fn take_warnings(&self) -> Vec<String> {
        std::mem::take(&mut *self.warnings.lock().unwrap_or_else(|p| p.into_inner()))
    }

    /// Pass 2: one item per image message, in log order. An `Err` is a frame that failed
    /// (a bad image message, an unusable camera_info); with `--skip-bad` it is counted as
    /// skipped and the run goes on, without it the run stops (spec/io.md 2.10).
    pub fn frames(&self) -> impl Iterator<Item = Result<ReplayFrame, Error>> + '_ {
        let mut stems: HashMap<i64, usize> = HashMap::new();
        self.log
            .messages_of(self.image.typed.channel_id)
            .map(move |m| {
                let frame = self.frame(m, &mut stems);
                if let Err(e) = &frame {
                    if self.opts.skip_bad
                        && matches!(e, Error::Decode { .. } | Error::Container { .. })
                    {
                        self.skipped.fetch_add(1, Ordering::Relaxed);
                    }
                }
                frame
            })
    }

    /// Decodes an image message to its header and pixels.
    fn decode_image(&self, m: &MessageRef) -> Result<(Header, DecodedImage, u64), Error> {
        let wire = self.image.typed.wire;
        let name = format!("{} at log time {}", self.image.topic, m.log_time);
        let mut mismatch = false;
        let ((header, image), publish) = match self.image.typed.kind {
            MessageKind::Image => self.decode_one(m, &self.image, |d| {
                let img = ros::decode_image_msg(d, wire)?;
                Ok((img.header.clone(), ros::decode_raw_image(&img)?))
            })?,
            _ => self.decode_one(m, &self.image, |d| {
                let img = ros::decode_compressed_image_msg(d, wire)?;
                let (decoded, differs) = ros::decode_compressed_image(&img, &name)?;
                mismatch = differs;
                Ok((img.header.clone(), decoded))
            })?,
        };
        if mismatch {
            self.warn_once(format!("magic {}", self.image.topic), || {
                format!(
                    "{}: declared format and data signature disagree; the signature wins",
                    self.image.topic
                )
            });
        }
        Ok((header, image, publish))
    }

    /// A projector for `intr`, reused while the intrinsics stay the same.
    fn projector_for(&self, intr: &Intrinsics) -> Projector {
        let mut cached = self.projector.lock().unwrap_or_else(|p| p.into_inner());
        match cached.as_ref() {
            Some((i, p)) if i == intr => p.clone(),
            _ => {
                let p = Projector::new(intr);
                *cached = Some((*intr, p.clone()));
                p
            }
        }
    }

    /// The camera_info with the nearest stamp (ties: the earlier).
    fn nearest_info(&self, t: i64) -> Option<&CameraInfo> {
        nearest_stamp(&self.info_stamps, t).map(|i| &self.infos[i])
    }

    /// Intrinsics at the image's resolution and the `/dcomplete/camera_info` for the frame.
    fn intrinsics(
        &self,
        header: &Header,
        w: u32,
        h: u32,
        stamp: i64,
    ) -> Result<(Intrinsics, CameraInfo, Option<String>), Error> {
        let (intr, info, k_changed, info_frame) = match (&self.opts.intrinsics, &self.camera_info) {
            (Some(intr), _) => {
                let scaled = intr.scaled_to(w, h);
                (
                    scaled,
                    camera_info_from_intrinsics(intr),
                    scaled != *intr,
                    None,
                )
            }
            (None, Some(sel)) => {
                let msg = self
                    .nearest_info(stamp)
                    .ok_or_else(|| Error::NoCameraInfo(sel.topic.clone()))?;
                let (intr, notes) =
                    ros::intrinsics_for_image(msg, &sel.topic, self.opts.rectified, w, h)?;
                if notes.unknown_model {
                    self.warn_once(format!("model {}", sel.topic), || {
                        format!(
                            "{}: unknown distortion model \"{}\" with zero D, used as none",
                            sel.topic, msg.distortion_model
                        )
                    });
                }
                if notes.rescaled {
                    self.warn_once(format!("rescaled {}", sel.topic), || {
                        format!("{}: image size {w} x {h} differs from the camera_info's; intrinsics rescaled", sel.topic)
                    });
                }
                let mut info = msg.clone();
                if self.opts.rectified {
                    info.distortion_model = "plumb_bob".into();
                    info.d = vec![0.0; 5];
                }
                (
                    intr,
                    info,
                    notes.k_changed,
                    Some(msg.header.frame_id.clone()),
                )
            }
            (None, None) => return Err(Error::NoCameraInfo(self.image.topic.clone())),
        };
        let k = [
            intr.fx, intr.skew, intr.cx, 0.0, intr.fy, intr.cy, 0.0, 0.0, 1.0,
        ];
        let p = if k_changed {
            [
                intr.fx, intr.skew, intr.cx, 0.0, 0.0, intr.fy, intr.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
            ]
        } else {
            info.p
        };
        let out = CameraInfo {
            header: header.clone(),
            height: h,
            width: w,
            k,
            p,
            binning_x: 0,
            binning_y: 0,
            roi: RegionOfInterest::default(),
            ..info
        };
        Ok((intr, out, info_frame))
    }

    fn frame(&self, m: &MessageRef, stems: &mut HashMap<i64, usize>) -> Result<ReplayFrame, Error> {
        let (header, image, publish) = self.decode_image(m)?;
        let stamp = self.stamp(header.stamp_ns, m.log_time, &self.image.topic);
        let repeat = stems.entry(stamp).or_insert(0);
        let stem = if *repeat == 0 {
            stamp.to_string()
        } else {
            format!("{stamp}-{repeat}")
        };
        if *repeat > 0 {
            self.warn(format!(
                "{}: image stamp {stamp} repeated, output named {stem}",
                self.image.topic
            ));
        }
        *repeat += 1;
        let (w, h) = (image.width as u32, image.height as u32);
        let (intrinsics, depth_camera_info, info_frame) = self.intrinsics(&header, w, h, stamp)?;

        let tau = (self.opts.max_dt * 1e9).round() as i64;
        let pairing = self.stamps.pair(stamp, tau);
        let mut frame = ReplayFrame {
            stem,
            stamp_ns: stamp,
            log_time_ns: m.log_time as i64,
            publish_time_ns: publish as i64,
            header,
            image,
            intrinsics,
            points: Vec::new(),
            points_in: 0,
            dropped: ReplayDrops::default(),
            radar_stamp_ns: pairing.dt_ns.map(|dt| stamp + dt),
            dt_ms: pairing.dt_ns.map(|dt| dt as f64 / 1e6),
            pairing_unambiguous: pairing.unambiguous,
            tf_error: None,
            depth_camera_info,
        };
        let Some(i) = pairing.paired else {
            return Ok(frame);
        };
        let cloud = &self.clouds[i].1;
        frame.points_in = cloud.points.len();
        let extrinsic = match self.opts.extrinsic {
            Some(e) => Ok(e),
            None => match self.camera_frame(&frame.header.frame_id, info_frame.as_deref()) {
                Some(cam) => {
                    let tol = (self.opts.tf_tolerance * 1e9).round() as i64;
                    self.tf
                        .lookup(cam, frame_name(&cloud.header.frame_id), stamp, tol)
                }
                None => Err("the image has no frame_id".to_string()),
            },
        };
        match extrinsic {
            Ok(e) => {
                let projector = self.projector_for(&frame.intrinsics);
                let (kept, dropped) = project_points(
                    &cloud.points,
                    &e,
                    &projector,
                    frame.image.width,
                    frame.image.height,
                );
                frame.points = kept;
                frame.dropped = dropped;
            }
            Err(reason) => frame.tf_error = Some(reason),
        }
        Ok(frame)
    }

    pub(crate) fn container(&self) -> &Container {
        &self.log
    }

    pub(crate) fn selected_image(&self) -> &Selected {
        &self.image
    }

    pub(crate) fn selected_camera_info(&self) -> Option<&Selected> {
        self.camera_info.as_ref()
    }
}

/// Index of the stamp nearest to `t` in `sorted` (ascending; equal stamps in log order):
/// ties between two stamps go to the earlier, among equal stamps to the first.
fn nearest_stamp(sorted: &[i64], t: i64) -> Option<usize> {
    let i = sorted.partition_point(|&s| s < t);
    let dist = |j: usize| (i128::from(sorted[j]) - i128::from(t)).abs();
    // the first of the run of equal stamps just before t
    let before = i
        .checked_sub(1)
        .map(|j| sorted.partition_point(|&s| s < sorted[j]));
    let after = (i < sorted.len()).then_some(i);
    match (before, after) {
        (Some(b), Some(a)) => Some(if dist(a) < dist(b) { a } else { b }),
        (b, a) => b.or(a),
    }
}

/// `/dcomplete/camera_info` contents from `--intrinsics` (spec/io.md 3.1).
fn camera_info_from_intrinsics(i: &Intrinsics) -> CameraInfo {
    let (model, d): (&str, Vec<f64>) = match i.distortion {
        Distortion::None => ("plumb_bob", vec![0.0; 5]),
        Distortion::PlumbBob(c) => ("plumb_bob", c.to_vec()),
        Distortion::RationalPolynomial(c) => ("rational_polynomial", c.to_vec()),
        Distortion::Equidistant(c) => ("equidistant", c.to_vec()),
    };
    CameraInfo {
        header: Header::default(),
        height: i.height,
        width: i.width,
        distortion_model: model.into(),
        d,
        k: [i.fx, i.skew, i.cx, 0.0, i.fy, i.cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            i.fx, i.skew, i.cx, 0.0, 0.0, i.fy, i.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        binning_x: 0,
        binning_y: 0,
        roi: RegionOfInterest::default(),
    }
}

#[cfg(test)]
mod tests {
    use super::nearest_stamp;

    #[test]
    fn nearest_camera_info_stamp() {
        let s = [10, 20, 20, 30, 40];
        // naive: smallest distance, then smallest stamp, then first index
        let naive = |t: i64| (0..s.len()).min_by_key(|&i| ((s[i] - t).abs(), s[i], i));
        for t in 0..50 {
            assert_eq!(nearest_stamp(&s, t), naive(t), "t = {t}");
        }
        assert_eq!(nearest_stamp(&s, 25), Some(1));
        assert_eq!(nearest_stamp(&[], 5), None);
    }
}
