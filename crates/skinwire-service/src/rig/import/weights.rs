//! Skin weights: a skinned primitive's `JOINTS_n`/`WEIGHTS_n` sets read,
//! mapped to skeleton joints and bounded by the influence limit, as the
//! mesh's influences.

use gltf::accessor::{DataType, Dimensions};

use super::accessors::{check_count, expect_type};
use super::builder::Builder;
use super::error::ImportError;
use super::skins::skin_root;
use crate::skin::SkinError;
use crate::skin::bindings::InfluencesBuilder;

impl Builder<'_> {
    /// A skinned primitive's influences: its `JOINTS_n`/`WEIGHTS_n` sets,
    /// mapped from the skin's joint indices to the skeleton's, bounded by
    /// the influence limit; a vertex whose weights are all zero follows the
    /// skin's root. Returns how many did.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn skin_weights(
        &mut self,
        skin: &gltf::Skin,
        (s, mesh): (usize, usize),
        prim: &gltf::Primitive,
        vcount: usize,
        joint_of: &[Option<usize>],
        influences: &mut InfluencesBuilder,
        list: &mut Vec<(usize, f32)>,
    ) -> Result<usize, ImportError> {
        let graph = self.graph;
        let mut zero_weight = 0;
        let map: Vec<usize> = skin
            .joints()
            .map(|j| joint_of[j.index()].expect("skin joints are in the skeleton"))
            .collect();
        let root = skin_root(skin, graph, &map, joint_of);
        let sets = self.read_weight_sets(prim, vcount)?;
        if sets.is_empty() {
            return Err(ImportError::Content(format!(
                "mesh {} primitive {} has a skin but no JOINTS_0/WEIGHTS_0",
                mesh,
                prim.index()
            )));
        }
        for v in 0..vcount {
            self.cancel.every(v)?;
            list.clear();
            for (joints, weights) in &sets {
                for c in 0..4 {
                    let (j, w) = (joints[v][c] as usize, weights[v][c]);
                    if j >= map.len() {
                        return Err(ImportError::Content(format!(
                            "mesh {} primitive {}: vertex {v} names joint {j}, but skin {s} has {} joints",
                            mesh,
                            prim.index(),
                            map.len()
                        )));
                    }
                    if w != 0.0 {
                        list.push((map[j], w));
                    }
                }
            }
            if list.len() > self.limits.influences {
                return Err(ImportError::Limit {
                    limit: "influences",
                    value: list.len(),
                    max: self.limits.influences,
                });
            }
            let sum: f32 = list.iter().map(|x| x.1).sum();
            if sum <= 0.0 && list.iter().all(|x| x.1 >= 0.0) {
                zero_weight += 1;
                list.clear();
                list.push((root, 1.0));
            }
            influences.push(list).map_err(|e| match e {
                SkinError::BadWeight { weight, .. } => ImportError::Content(format!(
                    "mesh {} primitive {}: vertex {v} has weight {weight}, which is not a finite, non-negative number",
                    mesh,
                    prim.index()
                )),
                other => ImportError::Skin(other),
            })?;
        }
        Ok(zero_weight)
    }

    /// Every `JOINTS_n`/`WEIGHTS_n` pair, as `[u16; 4]` and `[f32; 4]` rows.
    #[allow(clippy::type_complexity)]
    fn read_weight_sets(
        &self,
        prim: &gltf::Primitive,
        vcount: usize,
    ) -> Result<Vec<(Vec<[u16; 4]>, Vec<[f32; 4]>)>, ImportError> {
        let reader = prim.reader(self.data());
        let mut sets = Vec::new();
        for set in 0.. {
            let (Some(ja), Some(wa)) = (
                prim.get(&gltf::Semantic::Joints(set)),
                prim.get(&gltf::Semantic::Weights(set)),
            ) else {
                break;
            };
            expect_type(
                &ja,
                "JOINTS",
                Dimensions::Vec4,
                &[DataType::U8, DataType::U16],
                false,
            )?;
            expect_type(
                &wa,
                "WEIGHTS",
                Dimensions::Vec4,
                &[DataType::F32, DataType::U8, DataType::U16],
                true,
            )?;
            check_count(&ja, vcount, "JOINTS")?;
            check_count(&wa, vcount, "WEIGHTS")?;
            let joints: Vec<[u16; 4]> = reader
                .read_joints(set)
                .map(|j| j.into_u16().collect())
                .unwrap_or_else(|| vec![[0; 4]; vcount]);
            let weights: Vec<[f32; 4]> = reader
                .read_weights(set)
                .map(|w| w.into_f32().collect())
                .unwrap_or_else(|| vec![[0.0; 4]; vcount]);
            sets.push((joints, weights));
        }
        Ok(sets)
    }
}
