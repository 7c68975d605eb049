//! Stage capture and per-phase timing of a forward pass.

use std::time::{Duration, Instant};

use crate::tensor::Tensor;

/// Wall time spent in each phase of a forward pass (the `dcomplete bench` phase keys).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PhaseTimes {
    /// Patch embedding, class token and positional embedding.
    pub embed: Duration,
    /// qkv projection, attention and output projection.
    pub attention: Duration,
    /// fc1, GELU and fc2.
    pub mlp: Duration,
    /// LayerNorms, LayerScale residuals and the intermediate features.
    pub encoder_other: Duration,
    /// DPT projections, resizes and `layer_rn` convolutions.
    pub reassemble: Duration,
    /// RefineNet fusion blocks.
    pub fusion: Duration,
    /// Output convolutions, upsampling and the activation.
    pub head: Duration,
}

impl PhaseTimes {
    /// `(key, time)` for every phase, in forward order.
    pub fn entries(&self) -> [(&'static str, Duration); 7] {
        [
            ("embed", self.embed),
            ("attention", self.attention),
            ("mlp", self.mlp),
            ("encoder_other", self.encoder_other),
            ("reassemble", self.reassemble),
            ("fusion", self.fusion),
            ("head", self.head),
        ]
    }

    /// Encoder phases (embed, attention, mlp, encoder_other).
    pub fn encoder(&self) -> Duration {
        self.embed + self.attention + self.mlp + self.encoder_other
    }

    /// Decoder phases (reassemble, fusion, head).
    pub fn decoder(&self) -> Duration {
        self.reassemble + self.fusion + self.head
    }
}

/// Names a field of [`PhaseTimes`].
#[derive(Clone, Copy)]
pub(crate) enum Phase {
    Embed,
    Attention,
    Mlp,
    EncoderOther,
    Reassemble,
    Fusion,
    Head,
}

/// Receives `(stage name, tensor)`.
pub(crate) type StageSink<'a> = &'a mut dyn FnMut(&str, &Tensor);

/// Optional stage sink and phase timer threaded through the forward pass.
pub(crate) struct Trace<'a> {
    sink: Option<StageSink<'a>>,
    phases: Option<&'a mut PhaseTimes>,
}

impl<'a> Trace<'a> {
    pub fn new(sink: Option<StageSink<'a>>, phases: Option<&'a mut PhaseTimes>) -> Self {
        Trace { sink, phases }
    }

    /// Hands a copy of a stage to the sink, if there is one.
    pub fn emit(&mut self, name: &str, shape: &[usize], data: &[f32]) {
        if let Some(sink) = self.sink.as_mut() {
            // Shapes come from the network itself, so they always match the data.
            if let Ok(tensor) = Tensor::new(shape.to_vec(), data.to_vec()) {
                sink(name, &tensor);
            }
        }
    }

    /// Runs `f`, adding its wall time to `phase` when timing.
    pub fn timed<R>(&mut self, phase: Phase, f: impl FnOnce() -> R) -> R {
        let Some(times) = self.phases.as_mut() else {
            return f();
        };
        let start = Instant::now();
        let result = f();
        let slot = match phase {
            Phase::Embed => &mut times.embed,
            Phase::Attention => &mut times.attention,
            Phase::Mlp => &mut times.mlp,
            Phase::EncoderOther => &mut times.encoder_other,
            Phase::Reassemble => &mut times.reassemble,
            Phase::Fusion => &mut times.fusion,
            Phase::Head => &mut times.head,
        };
        *slot += start.elapsed();
        result
    }
}
