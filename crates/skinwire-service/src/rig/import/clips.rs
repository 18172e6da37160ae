//! Animations: each glTF animation as a [`Clip`] of the channels that
//! target skeleton joints and of the morph-weight channels of morphable
//! mesh nodes (channels on nodes that move no vertex are left out, with a
//! warning).

use gltf::accessor::{DataType, Dimensions};
use gltf::animation::util::ReadOutputs;

use super::accessors::expect_type;
use super::builder::Builder;
use super::error::ImportError;
use crate::rig::morph::MorphSets;
use crate::skin::Skeleton;
use crate::skin::clip::{Channel, Clip, Interpolation, Property, WeightChannel};

impl Builder<'_> {
    /// Step 5: every animation as a clip of the channels that move joints,
    /// its keys bounded by the decode budget before any is read.
    pub(super) fn read_clips(
        &mut self,
        joint_of: &[Option<usize>],
        skeleton: &Skeleton,
        morph: &MorphSets,
    ) -> Result<Vec<Clip>, ImportError> {
        let mut clips = Vec::new();
        // Channels may name the same accessors again and again; the keys
        // they decode together are bounded like the accessors themselves.
        let budget = self.decoded_budget;
        let decoded: u64 = self
            .doc
            .animations()
            .flat_map(|a| a.channels())
            .map(|ch| {
                let (i, o) = (ch.sampler().input(), ch.sampler().output());
                4 * i.count() as u64 + 4 * o.count() as u64 * o.dimensions().multiplicity() as u64
            })
            .sum();
        if decoded > budget {
            return Err(ImportError::Limit {
                limit: "decoded animation bytes",
                value: usize::try_from(decoded).unwrap_or(usize::MAX),
                max: usize::try_from(budget).unwrap_or(usize::MAX),
            });
        }
        for anim in self.doc.animations() {
            let a = anim.index();
            let name = anim
                .name()
                .map_or_else(|| format!("animation_{a}"), str::to_owned);
            let mut channels = Vec::new();
            let mut weights = Vec::new();
            let mut skipped = 0;
            for (c, ch) in anim.channels().enumerate() {
                self.cancel.every(c)?;
                let node = ch.target().node().index();
                if ch.target().property() == gltf::animation::Property::MorphTargetWeights {
                    // A channel that breaks glTF's rules is left out (a
                    // rig imported before weight channels were read must
                    // still import), and said so.
                    match morph.sets.iter().find(|s| s.node == node) {
                        Some(set) => match self.weight_channel(&ch, set.first, set.count) {
                            Ok(w) => weights.push(w),
                            Err(e) => self.warnings.push(format!(
                                "animation {a} (\"{name}\") channel {c}: {e}; left out"
                            )),
                        },
                        None => skipped += 1,
                    }
                    continue;
                }
                let Some(joint) = joint_of[node] else {
                    skipped += 1;
                    continue;
                };
                let property = match ch.target().property() {
                    gltf::animation::Property::Translation => Property::Translation,
                    gltf::animation::Property::Rotation => Property::Rotation,
                    gltf::animation::Property::Scale => Property::Scale,
                    // Taken above, before the joint lookup.
                    gltf::animation::Property::MorphTargetWeights => continue,
                };
                let sampler = ch.sampler();
                let input = sampler.input();
                expect_type(
                    &input,
                    "animation input",
                    Dimensions::Scalar,
                    &[DataType::F32],
                    false,
                )?;
                let output = sampler.output();
                match property {
                    Property::Rotation => expect_type(
                        &output,
                        "rotation output",
                        Dimensions::Vec4,
                        &[
                            DataType::F32,
                            DataType::I8,
                            DataType::U8,
                            DataType::I16,
                            DataType::U16,
                        ],
                        true,
                    )?,
                    _ => expect_type(
                        &output,
                        "translation/scale output",
                        Dimensions::Vec3,
                        &[DataType::F32],
                        false,
                    )?,
                }
                let interpolation = interpolation_of(&sampler);
                let reader = ch.reader(self.data());
                let times: Vec<f32> = reader
                    .read_inputs()
                    .map(Iterator::collect)
                    .unwrap_or_default();
                let values: Vec<f32> = match reader.read_outputs() {
                    Some(ReadOutputs::Translations(it)) => it.flatten().collect(),
                    Some(ReadOutputs::Scales(it)) => it.flatten().collect(),
                    Some(ReadOutputs::Rotations(r)) => r.into_f32().flatten().collect(),
                    Some(ReadOutputs::MorphTargetWeights(_)) | None => Vec::new(),
                };
                let channel = Channel::new(
                    skeleton.index(joint)?,
                    property,
                    interpolation,
                    times,
                    values,
                )
                .map_err(|e| channel_error(a, &name, c, e.into()))?;
                channels.push(channel);
            }
            if skipped > 0 {
                self.warnings.push(format!(
                    "animation {a}: {skipped} channels target nodes that move no vertex; ignored"
                ));
            }
            clips.push(Clip::with_weights(name, channels, weights));
        }
        Ok(clips)
    }

    /// A morph-weight channel of a node whose targets are `first..first +
    /// count`: float or normalised-integer weights, `count` per key.
    fn weight_channel(
        &self,
        ch: &gltf::animation::Channel,
        first: usize,
        count: usize,
    ) -> Result<WeightChannel, ImportError> {
        let sampler = ch.sampler();
        expect_type(
            &sampler.input(),
            "animation input",
            Dimensions::Scalar,
            &[DataType::F32],
            false,
        )?;
        expect_type(
            &sampler.output(),
            "weights output",
            Dimensions::Scalar,
            &[
                DataType::F32,
                DataType::I8,
                DataType::U8,
                DataType::I16,
                DataType::U16,
            ],
            true,
        )?;
        let interpolation = interpolation_of(&sampler);
        let reader = ch.reader(self.data());
        let times: Vec<f32> = reader
            .read_inputs()
            .map(Iterator::collect)
            .unwrap_or_default();
        let values: Vec<f32> = match reader.read_outputs() {
            Some(ReadOutputs::MorphTargetWeights(w)) => w.into_f32().collect(),
            _ => Vec::new(),
        };
        Ok(WeightChannel::new(
            first,
            count,
            interpolation,
            times,
            values,
        )?)
    }
}

/// The core's name for a sampler's interpolation.
fn interpolation_of(sampler: &gltf::animation::Sampler) -> Interpolation {
    match sampler.interpolation() {
        gltf::animation::Interpolation::Linear => Interpolation::Linear,
        gltf::animation::Interpolation::Step => Interpolation::Step,
        gltf::animation::Interpolation::CubicSpline => Interpolation::CubicSpline,
    }
}

/// A channel's error, naming its animation and index.
fn channel_error(a: usize, name: &str, c: usize, e: ImportError) -> ImportError {
    ImportError::Content(format!("animation {a} (\"{name}\") channel {c}: {e}"))
}
