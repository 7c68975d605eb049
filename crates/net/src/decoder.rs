//! The DPT decoder: reassemble (spec 4.7), RefineNet fusion (4.8) and head (4.9).

use rayon::prelude::*;

use crate::config::{HeadActivation, ModelConfig};
use crate::error::Result;
use crate::ops::conv::{Conv2d, ConvTranspose};
use crate::ops::math::{relu_inplace, sigmoid_inplace};
use crate::ops::{upsample_planes, Buf, Planes, SharedOut};
use crate::trace::{Phase, Trace};
use crate::weights::Scope;

/// Reads a square conv `[cout, cin, k, k]` (with bias when `bias`).
fn conv(vb: &mut Scope, name: &str, dims: [usize; 3], stride: usize, bias: bool) -> Result<Conv2d> {
    let [cout, cin, k] = dims;
    let mut vb = vb.pp(name);
    let weight = vb.get("weight", &[cout, cin, k, k])?;
    let bias = if bias {
        Some(vb.get("bias", &[cout])?)
    } else {
        None
    };
    Ok(Conv2d::new(&weight, bias, cin, cout, k, stride, k / 2))
}

/// Residual conv unit: `y + conv2(ReLU(conv1(ReLU(y))))`.
struct Rcu {
    conv1: Conv2d,
    conv2: Conv2d,
}

impl Rcu {
    fn load(vb: &mut Scope, f: usize) -> Result<Rcu> {
        Ok(Rcu {
            conv1: conv(vb, "conv1", [f, f, 3], 1, true)?,
            conv2: conv(vb, "conv2", [f, f, 3], 1, true)?,
        })
    }

    /// Consumes `y`: the residual is accumulated onto it in place.
    fn forward(&self, mut y: Planes) -> Planes {
        let inner = self.conv1.forward(&y, true);
        self.conv2.forward_into(&inner, true, &mut y.data, true);
        y
    }
}

/// One RefineNet fusion block (`refinenet{j}`).
struct Fusion {
    /// Applied to the skip input; `refinenet4` has none (its optional tensors are unused).
    rcu1: Option<Rcu>,
    rcu2: Rcu,
    out_conv: Conv2d,
}

impl Fusion {
    fn load(vb: &mut Scope, f: usize, has_skip: bool) -> Result<Fusion> {
        let rcu1 = if has_skip {
            Some(Rcu::load(&mut vb.pp("resConfUnit1"), f)?)
        } else {
            // refinenet4's first unit is never called: its tensors are optional and dropped.
            let mut unused = vb.pp("resConfUnit1");
            for name in ["conv1", "conv2"] {
                unused.get_optional(&format!("{name}.weight"), &[f, f, 3, 3])?;
                unused.get_optional(&format!("{name}.bias"), &[f])?;
            }
            None
        };
        Ok(Fusion {
            rcu1,
            rcu2: Rcu::load(&mut vb.pp("resConfUnit2"), f)?,
            out_conv: conv(vb, "out_conv", [f, f, 1], 1, true)?,
        })
    }

    /// `out_conv(Up(RCU2(x + RCU1(skip)), out_h, out_w))`, consuming its inputs, computed
    /// as `Up(out_conv(..))`: a 1x1 convolution commutes with bilinear resizing (whose
    /// weights sum to 1), so it runs on the 4x smaller map; the float32 error of the stages
    /// stays the same on the fixtures.
    fn forward(&self, x: Planes, skip: Option<Planes>, out_h: usize, out_w: usize) -> Planes {
        let y = match (&self.rcu1, skip) {
            (Some(rcu1), Some(skip)) => {
                let mut y = rcu1.forward(skip);
                y.data
                    .par_iter_mut()
                    .zip(&x.data[..])
                    .for_each(|(a, b)| *a += b);
                y
            }
            _ => x,
        };
        let y = self.rcu2.forward(y);
        upsample_planes(&self.out_conv.forward(&y, false), out_h, out_w)
    }
}

/// Projections, resizes, `layer_rn` convs, four fusion blocks and the head.
pub(crate) struct Decoder {
    projects: Vec<Conv2d>,
    resize0: ConvTranspose,
    resize1: ConvTranspose,
    resize3: Conv2d,
    layer_rn: Vec<Conv2d>,
    /// `refinenet1..4` at indices 0..3.
    refine: Vec<Fusion>,
    output_conv1: Conv2d,
    output_conv2: Conv2d,
    /// `output_conv2.2`, the 1x1 conv to one channel: weight `[F_h]` and bias, fused into
    /// `output_conv2.0`'s epilogue.
    logits: (Vec<f32>, f32),
    head: HeadActivation,
    patch: usize,
}

impl Decoder {
    /// Reads every `depth_head.*` tensor.
    pub fn load(vb: &mut Scope, cfg: &ModelConfig) -> Result<Decoder> {
        let (d, f, c) = (cfg.embed_dim, cfg.features, cfg.out_channels);
        let mut projects = Vec::new();
        for (k, &ck) in c.iter().enumerate() {
            projects.push(conv(vb, &format!("projects.{k}"), [ck, d, 1], 1, true)?);
        }
        let mut transposed = |k: usize, factor: usize| -> Result<ConvTranspose> {
            let mut r = vb.pp(&format!("resize_layers.{k}"));
            let weight = r.get("weight", &[c[k], c[k], factor, factor])?;
            let bias = r.get("bias", &[c[k]])?;
            Ok(ConvTranspose::from_checkpoint(&weight, bias, c[k], factor))
        };
        let resize0 = transposed(0, 4)?;
        let resize1 = transposed(1, 2)?;
        let resize3 = conv(vb, "resize_layers.3", [c[3], c[3], 3], 2, true)?;
        let mut scratch = vb.pp("scratch");
        let mut layer_rn = Vec::new();
        for (k, &ck) in c.iter().enumerate() {
            layer_rn.push(conv(
                &mut scratch,
                &format!("layer{}_rn", k + 1),
                [f, ck, 3],
                1,
                false,
            )?);
        }
        let mut refine = Vec::new();
        for j in 1..=4 {
            refine.push(Fusion::load(
                &mut scratch.pp(&format!("refinenet{j}")),
                f,
                j < 4,
            )?);
        }
        Ok(Decoder {
            projects,
            resize0,
            resize1,
            resize3,
            layer_rn,
            refine,
            output_conv1: conv(&mut scratch, "output_conv1", [f / 2, f, 3], 1, true)?,
            output_conv2: conv(
                &mut scratch,
                "output_conv2.0",
                [cfg.head_hidden, f / 2, 3],
                1,
                true,
            )?,
            logits: {
                let mut last = scratch.pp("output_conv2.2");
                let weight = last.get("weight", &[1, cfg.head_hidden, 1, 1])?;
                (weight, last.get("bias", &[1])?[0])
            },
            head: cfg.head,
            patch: cfg.patch_size,
        })
    }

    /// `depth` `[H_p P, W_p P]` (after the head activation) from the four features.
    pub fn forward(
        &self,
        features: &[Buf; 4],
        hp: usize,
        wp: usize,
        trace: &mut Trace,
    ) -> Vec<f32> {
        let mut rn = Vec::with_capacity(4);
        for (k, feature) in features.iter().enumerate() {
            let projected = trace.timed(Phase::Reassemble, || {
                project(&self.projects[k], feature, hp, wp)
            });
            trace.emit(
                &format!("dpt.project{k}"),
                &projected.stage_shape(),
                &projected.data,
            );
            let resized = trace.timed(Phase::Reassemble, || match k {
                0 => self.resize0.forward(&projected),
                1 => self.resize1.forward(&projected),
                2 => projected,
                _ => self.resize3.forward(&projected, false),
            });
            trace.emit(
                &format!("dpt.resize{k}"),
                &resized.stage_shape(),
                &resized.data,
            );
            let r = trace.timed(Phase::Reassemble, || {
                self.layer_rn[k].forward(&resized, false)
            });
            trace.emit(&format!("dpt.layer_rn{k}"), &r.stage_shape(), &r.data);
            rn.push(r);
        }
        let sizes: Vec<(usize, usize)> = rn.iter().map(|r| (r.h, r.w)).collect();
        let mut path = rn.pop().expect("four layer_rn maps");
        // refinenet4 fuses R_3 alone; refinenet j < 4 fuses path_{j+1} with R_{j-1}, each
        // resized to the next map's size (refinenet1: twice R_0's).
        for j in (1..=4).rev() {
            let skip = if j < 4 { rn.pop() } else { None };
            let (h, w) = if j > 1 {
                sizes[j - 2]
            } else {
                (2 * sizes[0].0, 2 * sizes[0].1)
            };
            path = trace.timed(Phase::Fusion, || {
                self.refine[j - 1].forward(path, skip, h, w)
            });
            trace.emit(&format!("dpt.path{j}"), &path.stage_shape(), &path.data);
        }
        let conv1 = trace.timed(Phase::Head, || self.output_conv1.forward(&path, false));
        trace.emit("head.conv1", &conv1.stage_shape(), &conv1.data);
        let (h_in, w_in) = (hp * self.patch, wp * self.patch);
        let mut logits = trace.timed(Phase::Head, || {
            let mut logits = Buf::overwritten(h_in * w_in);
            let dst = SharedOut(logits.as_mut_ptr());
            // The upsampling, output_conv2.0 + ReLU + output_conv2.2 per pixel band, so the
            // F_h-channel full-resolution maps never exist.
            self.output_conv2
                .forward_tiles(&conv1, (h_in, w_in), |c0, cols, tile| {
                    // SAFETY: each band writes only its own pixels [c0, c0 + cols) of `logits`,
                    // which outlives the parallel loop.
                    let out = unsafe { std::slice::from_raw_parts_mut(dst.get().add(c0), cols) };
                    relu_weighted_sum(tile, &self.logits.0, self.logits.1, out);
                });
            Planes::new(1, h_in, w_in, logits)
        });
        trace.emit("head.logits", &logits.stage_shape(), &logits.data);
        trace.timed(Phase::Head, || match self.head {
            HeadActivation::Sigmoid => logits.data.par_chunks_mut(4096).for_each(sigmoid_inplace),
            HeadActivation::Relu => logits.data.par_chunks_mut(4096).for_each(relu_inplace),
        });
        trace.emit("depth", &logits.stage_shape(), &logits.data);
        logits.data.into_vec()
    }
}

/// 1x1 projection of token features `[H_p W_p, D]` to planes `[C_k, H_p, W_p]`.
fn project(conv: &Conv2d, feature: &[f32], hp: usize, wp: usize) -> Planes {
    Planes::new(conv.cout, hp, wp, conv.forward_tokens(feature, hp * wp))
}

crate::ops::math::multiversion! {
    /// `out[q] = bias + sum_o w[o] max(tile[o][q], 0)` for a `[w.len(), out.len()]` tile.
    fn relu_weighted_sum(tile: &[f32], w: &[f32], bias: f32, out: &mut [f32]) {
        out.fill(bias);
        for (row, &wo) in tile.chunks_exact(out.len()).zip(w) {
            out.iter_mut().zip(row).for_each(|(o, &v)| *o += wo * v.max(0.0));
        }
    }
}
