//! The DINOv2 ViT encoder up to the last intermediate layer (spec 4.2-4.6).

use std::sync::{Arc, Mutex};

use rayon::prelude::*;

use crate::config::ModelConfig;
use crate::error::Result;
use crate::ops::attention::attention;
use crate::ops::conv::PatchEmbed;
use crate::ops::norm::LayerNorm;
use crate::ops::{bicubic_pos_embed, mlp_residual, Buf, Epilogue, Linear};
use crate::trace::{Phase, Trace};
use crate::weights::Scope;

/// One pre-norm transformer block with LayerScale on both branches.
struct Block {
    norm1: LayerNorm,
    qkv: Linear,
    /// The attention's output projection with LayerScale `ls1` folded in.
    proj: Linear,
    norm2: LayerNorm,
    fc1: Linear,
    /// The MLP's second layer with LayerScale `ls2` folded in.
    fc2: Linear,
}

/// A positional embedding resampled to a `(hp, wp)` patch grid.
type PosCache = (usize, usize, Arc<Vec<f32>>);

/// Patch embedding, class token, positional embedding, blocks `0..=l_3` and the final norm.
pub(crate) struct Encoder {
    patch: PatchEmbed,
    cls: Vec<f32>,
    pos_embed: Vec<f32>,
    grid: usize,
    /// The positional embedding resampled to the last grid seen (`hp`, `wp`): a video or an
    /// image folder repeats one size, and the f64 bicubic resampling costs as much as the
    /// patch embedding itself.
    pos_cache: Mutex<Option<PosCache>>,
    blocks: Vec<Block>,
    norm: LayerNorm,
    heads: usize,
    layers: [usize; 4],
}

fn layer_norm(vb: &mut Scope, name: &str, d: usize) -> Result<LayerNorm> {
    let mut vb = vb.pp(name);
    Ok(LayerNorm {
        weight: vb.get("weight", &[d])?,
        bias: vb.get("bias", &[d])?,
    })
}

/// `name.weight` (`[out, inp]`) and `name.bias` (`[out]`).
fn weight_and_bias(vb: &mut Scope, name: &str, [out, inp]: [usize; 2]) -> Result<[Vec<f32>; 2]> {
    let mut vb = vb.pp(name);
    Ok([vb.get("weight", &[out, inp])?, vb.get("bias", &[out])?])
}

fn linear(vb: &mut Scope, name: &str, out: usize, inp: usize) -> Result<Linear> {
    let [weight, bias] = weight_and_bias(vb, name, [out, inp])?;
    Ok(Linear::new(&weight, bias))
}

/// A linear layer followed by LayerScale `gamma` (`name`, `[out]`), folded together.
fn scaled_linear(vb: &mut Scope, name: &str, gamma: &str, dims: [usize; 2]) -> Result<Linear> {
    let gamma = vb.get(gamma, &[dims[0]])?;
    let [weight, bias] = weight_and_bias(vb, name, dims)?;
    Ok(Linear::with_layer_scale(&weight, &bias, &gamma))
}

/// Working buffers of the blocks, allocated once per forward pass.
struct Buffers {
    normed: Buf,
    /// q, k and v per head, `[3][heads][t][d_h]` (the attention's layout).
    qkv: Buf,
    heads: Buf,
}

impl Encoder {
    /// Reads every `pretrained.*` tensor (blocks after `l_3` are checked, then dropped).
    pub fn load(vb: &mut Scope, cfg: &ModelConfig) -> Result<Encoder> {
        let (d, m, p, g) = (cfg.embed_dim, cfg.mlp_dim, cfg.patch_size, cfg.pos_grid);
        let cls = vb.get("cls_token", &[1, 1, d])?;
        let pos_embed = vb.get("pos_embed", &[1, 1 + g * g, d])?;
        vb.get_optional("mask_token", &[1, d])?;
        let mut pe = vb.pp("patch_embed.proj");
        let weight = pe.get("weight", &[d, cfg.in_channels, p, p])?;
        let patch = PatchEmbed::new(&weight, pe.get("bias", &[d])?, cfg.in_channels, p);
        let mut blocks = Vec::new();
        for i in 0..cfg.depth {
            let mut b = vb.pp(&format!("blocks.{i}"));
            let block = Block {
                norm1: layer_norm(&mut b, "norm1", d)?,
                qkv: linear(&mut b, "attn.qkv", 3 * d, d)?,
                proj: scaled_linear(&mut b, "attn.proj", "ls1.gamma", [d, d])?,
                norm2: layer_norm(&mut b, "norm2", d)?,
                fc1: linear(&mut b, "mlp.fc1", m, d)?,
                fc2: scaled_linear(&mut b, "mlp.fc2", "ls2.gamma", [d, m])?,
            };
            // Blocks after l_3 cannot affect the output (spec 4.6).
            if i <= cfg.intermediate_layers[3] {
                blocks.push(block);
            }
        }
        Ok(Encoder {
            patch,
            cls,
            pos_embed,
            grid: g,
            pos_cache: Mutex::new(None),
            blocks,
            norm: layer_norm(vb, "norm", d)?,
            heads: cfg.num_heads,
            layers: cfg.intermediate_layers,
        })
    }

    /// The four normed intermediate features `[H_p W_p, D]` of the image `x` (`[C_in, h, w]`,
    /// multiples of the patch size).
    pub fn forward(&self, x: &[f32], h: usize, w: usize, trace: &mut Trace) -> [Buf; 4] {
        let d = self.cls.len();
        let (hp, wp) = (h / self.patch.patch, w / self.patch.patch);
        let t = 1 + hp * wp;
        let mut z = Buf::zeroed(t * d);
        trace.timed(Phase::Embed, || {
            self.patch.forward(x, h, w, &mut z[d..]);
            z[..d].copy_from_slice(&self.cls);
            let pos = self.resampled_pos_embed(hp, wp);
            z.par_iter_mut().zip(&pos[..]).for_each(|(v, p)| *v += p);
        });
        trace.emit("encoder.embed", &[1, t, d], &z);
        let mut buf = Buffers {
            normed: Buf::overwritten(t * d),
            qkv: Buf::overwritten(t * 3 * d),
            heads: Buf::overwritten(t * d),
        };
        let mut features: [Buf; 4] = Default::default();
        let mut next = 0;
        for (l, block) in self.blocks.iter().enumerate() {
            self.block(block, &mut z, &mut buf, trace);
            if next < 4 && self.layers[next] == l {
                let feature = trace.timed(Phase::EncoderOther, || {
                    self.norm.forward(&z, &mut buf.normed);
                    Buf::copy_of(&buf.normed[d..])
                });
                trace.emit(&format!("encoder.feature{next}"), &[1, t - 1, d], &feature);
                features[next] = feature;
                next += 1;
            }
        }
        features
    }

    /// The positional embedding for a `hp x wp` patch grid, from the cache when the grid is
    /// the last one seen.
    fn resampled_pos_embed(&self, hp: usize, wp: usize) -> Arc<Vec<f32>> {
        // A poisoned lock only means another forward panicked; the cache is then rebuilt.
        let mut cache = self.pos_cache.lock().unwrap_or_else(|e| e.into_inner());
        match &*cache {
            Some((h, w, pos)) if (*h, *w) == (hp, wp) => Arc::clone(pos),
            _ => {
                let d = self.cls.len();
                let pos = Arc::new(bicubic_pos_embed(&self.pos_embed, self.grid, d, hp, wp));
                *cache = Some((hp, wp, Arc::clone(&pos)));
                pos
            }
        }
    }

    fn block(&self, b: &Block, z: &mut [f32], buf: &mut Buffers, trace: &mut Trace) {
        let d = self.cls.len();
        let t = z.len() / d;
        trace.timed(Phase::EncoderOther, || b.norm1.forward(z, &mut buf.normed));
        trace.timed(Phase::Attention, || {
            b.qkv
                .forward_parts(&buf.normed, &mut buf.qkv, d / self.heads);
            attention(&buf.qkv, t, d, self.heads, &mut buf.heads);
            b.proj.forward(&buf.heads, z, Epilogue::Add);
        });
        trace.timed(Phase::EncoderOther, || b.norm2.forward(z, &mut buf.normed));
        trace.timed(Phase::Mlp, || mlp_residual(&b.fc1, &b.fc2, &buf.normed, z));
    }
}
