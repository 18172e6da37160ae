//! Morph weights into a frame's pose: a pose's `morph` resolved against
//! the rig's morphable meshes (`rig::morph`), over their default weights.
//! Here because it joins the wire's JSON and the rig, which do not know
//! each other.

use std::collections::BTreeMap;

use thiserror::Error;

use crate::rig::{MorphKeyError, MorphSet, Rig};
use crate::skin::Pose;
use crate::wire::pose::MorphWeightsJson;

/// Why a pose's morph weights were refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MorphError {
    /// The rig has no morph targets, and the pose gave weights.
    #[error("the rig has no morph targets, so a pose's \"morph\" has nothing to set")]
    NoTargets,
    /// The key names no mesh, or several.
    #[error(transparent)]
    Key(#[from] MorphKeyError),
    /// A list of weights that is not one per target.
    #[error(
        "morph \"{key}\": {got} weights for {expected} targets (give one per target, or name them)"
    )]
    Count {
        /// The mesh key.
        key: String,
        /// Weights given.
        got: usize,
        /// Targets the mesh has.
        expected: usize,
    },
    /// A target name the mesh does not have.
    #[error("morph \"{key}\": no target \"{name}\" (its targets: {known})")]
    UnknownTarget {
        /// The mesh key.
        key: String,
        /// The name given.
        name: String,
        /// The mesh's target names (or indices), the first few.
        known: String,
    },
    /// A weight beyond f32 range or ±10000.
    #[error("morph \"{key}\": the weight of target {target} is not a finite number within ±10000")]
    NotFinite {
        /// The mesh key.
        key: String,
        /// The target's index in its mesh.
        target: usize,
    },
}

/// Sets `pose`'s morph weights: the rig's defaults, then what `morph`
/// gives. A key is looked up among the rig's morphable meshes (a few
/// small allocations per key, at the edge where the JSON was parsed).
pub fn fill_morph(
    rig: &Rig,
    morph: &BTreeMap<String, MorphWeightsJson>,
    pose: &mut Pose,
) -> Result<(), MorphError> {
    default_morph(rig, pose);
    apply_morph(rig, morph, pose)
}

/// Writes what `morph` gives over `pose`'s weights as they are (the
/// defaults, or a blend of clip layers).
pub fn apply_morph(
    rig: &Rig,
    morph: &BTreeMap<String, MorphWeightsJson>,
    pose: &mut Pose,
) -> Result<(), MorphError> {
    if rig.morph.target_count() == 0 {
        return if morph.is_empty() {
            Ok(())
        } else {
            Err(MorphError::NoTargets)
        };
    }
    for (key, value) in morph {
        for set in rig.morph.select(key)? {
            let weights = &mut pose.morph_weights_mut()[set.first..set.first + set.count];
            set_weights(key, set, value, weights)?;
        }
    }
    Ok(())
}

/// Sets `pose`'s morph weights to the rig's defaults (none for a rig
/// without targets).
pub fn default_morph(rig: &Rig, pose: &mut Pose) {
    pose.set_morph_weights(&rig.morph.defaults);
}

/// One mesh's weights from a list or by name, each checked.
fn set_weights(
    key: &str,
    set: &MorphSet,
    value: &MorphWeightsJson,
    out: &mut [f32],
) -> Result<(), MorphError> {
    let finite = |target: usize, w: f32| {
        if w.abs() <= crate::skin::morph::MAX_WEIGHT {
            Ok(w)
        } else {
            Err(MorphError::NotFinite {
                key: key.to_owned(),
                target,
            })
        }
    };
    match value {
        MorphWeightsJson::List(ws) => {
            if ws.len() != set.count {
                return Err(MorphError::Count {
                    key: key.to_owned(),
                    got: ws.len(),
                    expected: set.count,
                });
            }
            for (t, (o, &w)) in out.iter_mut().zip(ws).enumerate() {
                *o = finite(t, w)?;
            }
        }
        MorphWeightsJson::Named(map) => {
            for (name, &w) in map {
                let t = set.target(name).ok_or_else(|| MorphError::UnknownTarget {
                    key: key.to_owned(),
                    name: name.clone(),
                    known: known_targets(set),
                })?;
                out[t] = finite(t, w)?;
            }
        }
    }
    Ok(())
}

/// The first few target names of a set, or its index range.
fn known_targets(set: &MorphSet) -> String {
    if set.target_names.is_empty() {
        return format!("unnamed, by index 0 to {}", set.count.saturating_sub(1));
    }
    let mut names: Vec<&str> = set
        .target_names
        .iter()
        .take(8)
        .map(String::as_str)
        .collect();
    if set.target_names.len() > 8 {
        names.push("…");
    }
    names.join(", ")
}
