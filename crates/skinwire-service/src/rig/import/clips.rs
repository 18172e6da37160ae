//! Animations: each glTF animation as a [`Clip`] of the channels that
//! target skeleton joints (morph-target weight channels and channels on
//! nodes that move no vertex are left out, with a warning).

use gltf::accessor::{DataType, Dimensions};
use gltf::animation::util::ReadOutputs;

use super::accessors::expect_type;
use super::builder::Builder;
use super::error::ImportError;
use crate::skin::Skeleton;
use crate::skin::clip::{Channel, Clip, Interpolation, Property};

impl Builder<'_> {
    /// Step 5: every animation as a clip of the channels that move joints,
    /// its keys bounded by the decode budget before any is read.
    pub(super) fn read_clips(
        &mut self,
        joint_of: &[Option<usize>],
        skeleton: &Skeleton,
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
            let mut skipped = 0;
            let mut morph = false;
            for (c, ch) in anim.channels().enumerate() {
                self.cancel.every(c)?;
                let node = ch.target().node().index();
                let Some(joint) = joint_of[node] else {
                    skipped += 1;
                    continue;
                };
                let property = match ch.target().property() {
                    gltf::animation::Property::Translation => Property::Translation,
                    gltf::animation::Property::Rotation => Property::Rotation,
                    gltf::animation::Property::Scale => Property::Scale,
                    gltf::animation::Property::MorphTargetWeights => {
                        morph = true;
                        continue;
                    }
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
                let interpolation = match sampler.interpolation() {
                    gltf::animation::Interpolation::Linear => Interpolation::Linear,
                    gltf::animation::Interpolation::Step => Interpolation::Step,
                    gltf::animation::Interpolation::CubicSpline => Interpolation::CubicSpline,
                };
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
                .map_err(|e| {
                    ImportError::Content(format!("animation {a} (\"{name}\") channel {c}: {e}"))
                })?;
                channels.push(channel);
            }
            if skipped > 0 {
                self.warnings.push(format!(
                    "animation {a}: {skipped} channels target nodes that move no vertex; ignored"
                ));
            }
            if morph {
                self.warnings.push(format!(
                    "animation {a}: morph-target weight channels are ignored"
                ));
            }
            clips.push(Clip::new(name, channels));
        }
        Ok(clips)
    }
}
