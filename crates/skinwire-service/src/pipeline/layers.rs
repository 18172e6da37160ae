//! Clip layers into a frame's pose: a request's layers (`wire::layer`)
//! resolved once against the rig into a [`LayerPlan`] (clips by index,
//! masks as joint sets, weights and times checked), then blended by the
//! core (`skin::layer`) frame after frame. A playback advances every
//! layer's time by the same amount.

use thiserror::Error;

use crate::rig::{ClipSel, Rig};
use crate::skin::clip::Wrap;
use crate::skin::layer::{
    Blend, ClipSample, JointMask, Layer, LayerScratch, MAX_LAYERS, blend_layers,
};
use crate::skin::{Pose, SkinError};
use crate::wire::bones_blending::JointRef;
use crate::wire::layer::LayerJson;
use crate::wire::select::ClipKey;

/// Why a request's layers were refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum LayerError {
    /// A clip the rig does not have.
    #[error("layer {layer}: the rig has no clip {clip} (clips are listed in the rig summary)")]
    UnknownClip {
        /// The layer's index.
        layer: usize,
        /// The clip as given.
        clip: String,
    },
    /// A mask joint the skeleton does not have.
    #[error("layer {layer}: mask: {reason}")]
    UnknownJoint {
        /// The layer's index.
        layer: usize,
        /// The skeleton's answer.
        reason: String,
    },
    /// A weight outside `[0, 1]`.
    #[error("layer {layer}: weight {weight} is not within [0, 1]")]
    BadWeight {
        /// The layer's index.
        layer: usize,
        /// The weight given.
        weight: f32,
    },
    /// A time that is not a finite number.
    #[error("layer {layer}: time {time} is not a finite number of seconds")]
    BadTime {
        /// The layer's index.
        layer: usize,
        /// The time given.
        time: f32,
    },
}

/// One layer, resolved against the rig.
#[derive(Debug, Clone)]
struct PlannedLayer {
    clip: usize,
    time: f32,
    /// `None`: the caller's wrap (a playback's `loop`, else clamp).
    wrap: Option<Wrap>,
    weight: f32,
    /// An additive layer's reference: clip and time.
    reference: Option<(usize, f32)>,
    mask: Option<JointMask>,
}

/// A request's layers, resolved once against one rig.
#[derive(Debug, Clone)]
pub struct LayerPlan {
    layers: Vec<PlannedLayer>,
}

impl LayerPlan {
    /// Resolves `layers` (already shape-checked by
    /// `wire::layer::check_layers`) against `rig`.
    pub fn resolve(rig: &Rig, layers: &[LayerJson]) -> Result<Self, LayerError> {
        let layers = layers
            .iter()
            .take(MAX_LAYERS)
            .enumerate()
            .map(|(i, l)| plan_one(rig, i, l))
            .collect::<Result<_, _>>()?;
        Ok(Self { layers })
    }

    /// How many layers.
    pub fn len(&self) -> usize {
        self.layers.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.layers.is_empty()
    }

    /// Blends the plan into `pose`, every layer's time moved by `advance`
    /// seconds; a layer without its own `loop` wraps by `wrap`. Allocates
    /// nothing once `scratch` and `pose` have served one frame of the rig.
    pub fn blend_into(
        &self,
        rig: &Rig,
        advance: f32,
        wrap: Wrap,
        scratch: &mut LayerScratch,
        pose: &mut Pose,
    ) -> Result<(), SkinError> {
        let Some(first) = self.layers.first() else {
            return blend_layers(rig.mesh.skeleton(), &[], &rig.morph.defaults, scratch, pose);
        };
        // A fixed array rather than a list per frame: the unused places
        // hold a copy of the first layer and are not passed on.
        let filler = self.layer(rig, first, advance, wrap);
        let mut layers = [filler; MAX_LAYERS];
        for (slot, l) in layers.iter_mut().zip(&self.layers) {
            *slot = self.layer(rig, l, advance, wrap);
        }
        let n = self.layers.len();
        blend_layers(
            rig.mesh.skeleton(),
            &layers[..n],
            &rig.morph.defaults,
            scratch,
            pose,
        )
    }

    fn layer<'a>(
        &'a self,
        rig: &'a Rig,
        l: &'a PlannedLayer,
        advance: f32,
        wrap: Wrap,
    ) -> Layer<'a> {
        let clip = &rig.clips[l.clip];
        let blend = match l.reference {
            None => Blend::Override,
            Some((r, time)) => Blend::Additive {
                reference: ClipSample {
                    clip: &rig.clips[r],
                    time,
                    wrap: Wrap::Clamp,
                },
            },
        };
        Layer {
            sample: ClipSample {
                clip,
                time: l.time + advance,
                wrap: l.wrap.unwrap_or(wrap),
            },
            weight: l.weight,
            blend,
            mask: l.mask.as_ref(),
        }
    }
}

fn plan_one(rig: &Rig, i: usize, l: &LayerJson) -> Result<PlannedLayer, LayerError> {
    let find = |key: &ClipKey| {
        rig.select_clip(clip_sel(key))
            .map(|(index, c)| (index, c.start()))
            .ok_or_else(|| LayerError::UnknownClip {
                layer: i,
                clip: clip_sel(key).to_string(),
            })
    };
    let time = |given: Option<f32>, start: f32| match given {
        Some(t) if !t.is_finite() => Err(LayerError::BadTime { layer: i, time: t }),
        Some(t) => Ok(t),
        None => Ok(start),
    };
    let (clip, start) = find(&l.clip)?;
    let weight = l.weight.unwrap_or(1.0);
    if !(0.0..=1.0).contains(&weight) {
        return Err(LayerError::BadWeight { layer: i, weight });
    }
    let reference = if l.additive {
        let r = l.reference.as_ref();
        let (rc, rstart) = match r.and_then(|r| r.clip.as_ref()) {
            Some(key) => find(key)?,
            None => (clip, start),
        };
        Some((rc, time(r.and_then(|r| r.time), rstart)?))
    } else {
        None
    };
    let skeleton = rig.mesh.skeleton();
    let mask = l
        .mask
        .as_ref()
        .map(|joints| {
            // By index without a string; a name is one scan of the
            // skeleton (a mask has at most `MAX_MASK` entries).
            let roots = joints
                .iter()
                .map(|j| match j {
                    JointRef::Index(i) => skeleton.index(*i),
                    JointRef::Name(n) => skeleton.resolve(n),
                })
                .collect::<Result<Vec<_>, _>>()
                .map_err(|e| LayerError::UnknownJoint {
                    layer: i,
                    reason: e.to_string(),
                })?;
            Ok(JointMask::new(skeleton, &roots))
        })
        .transpose()?;
    Ok(PlannedLayer {
        clip,
        time: time(l.time, start)?,
        wrap: l
            .looping
            .map(|lp| if lp { Wrap::Loop } else { Wrap::Clamp }),
        weight,
        reference,
        mask,
    })
}

/// The rig's selector for a clip a request names (`wire` and `rig` do not
/// know each other; the pipeline joins them).
pub fn clip_sel(key: &ClipKey) -> ClipSel<'_> {
    match key {
        ClipKey::Name(n) => ClipSel::Name(n),
        ClipKey::Index(i) => ClipSel::Index(*i),
    }
}
