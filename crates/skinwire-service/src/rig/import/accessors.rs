//! Accessors: every accessor's layout checked against its buffer view
//! before any data is read, what the accessors decode to (bounded by the
//! decode budget), and the type and count checks each attribute passes
//! before the gltf crate's readers run.

use gltf::accessor::{DataType, Dimensions};

use super::error::{ImportError, layout};
use super::limits::{ImportLimits, decoded_budget};

/// Bytes `acc` decodes to when read once: at least 4 bytes a component
/// (integers widen to f32 or u32).
fn decoded_bytes(acc: &gltf::Accessor) -> u64 {
    acc.count() as u64 * (acc.size() as u64).max(4 * acc.dimensions().multiplicity() as u64)
}

/// Bytes reading primitive `p` decodes: its attributes, indices and morph
/// targets, each as often as it is read.
pub(super) fn primitive_decoded_bytes(p: &gltf::Primitive) -> u64 {
    let attributes: u64 = p.attributes().map(|(_, a)| decoded_bytes(&a)).sum();
    let indices = p.indices().map_or(0, |a| decoded_bytes(&a));
    let targets: u64 = p
        .morph_targets()
        .map(|t| {
            [t.positions(), t.normals(), t.tangents()]
                .into_iter()
                .flatten()
                .map(|a| decoded_bytes(&a))
                .sum::<u64>()
        })
        .sum();
    attributes + indices + targets
}

/// Every accessor fits its view (and its sparse data theirs), and
/// all of them together stay within the element limit and decode budget.
pub(super) fn check_accessors(
    doc: &gltf::Document,
    buffers: &[Vec<u8>],
    limits: &ImportLimits,
    input_len: usize,
) -> Result<(), ImportError> {
    for acc in doc.accessors() {
        let i = acc.index();
        let count = acc.count() as u64;
        let comp = acc.data_type().size() as u64;
        let elem = acc.size() as u64;
        if let Some(view) = acc.view() {
            let offset = acc.offset() as u64;
            let stride = view.stride().map_or(elem, |s| s as u64);
            if !offset.is_multiple_of(comp) {
                return Err(layout(
                    "accessor",
                    i,
                    format!("byteOffset {offset} is not a multiple of its component size {comp}"),
                ));
            }
            if stride < elem || !stride.is_multiple_of(comp) {
                return Err(layout(
                    "accessor",
                    i,
                    format!("byte stride {stride} does not fit elements of {elem} bytes"),
                ));
            }
            if count > 0 {
                let need = offset + stride * (count - 1) + elem;
                if need > view.length() as u64 {
                    return Err(layout(
                        "accessor",
                        i,
                        format!(
                            "{count} elements need {need} bytes, but buffer view {} has {}",
                            view.index(),
                            view.length()
                        ),
                    ));
                }
            }
        }
        // An accessor without a buffer view is all zeros (spec §3.6.2.3),
        // plus its sparse values if any: nothing to bound here.
        if let Some(sparse) = acc.sparse() {
            let n = sparse.count() as u64;
            if n == 0 {
                return Err(layout(
                    "accessor",
                    i,
                    "sparse.count is 0; it must be at least 1",
                ));
            }
            if n > count {
                return Err(layout(
                    "accessor",
                    i,
                    format!("sparse.count {n} exceeds the accessor count {count}"),
                ));
            }
            let idx = sparse.indices();
            let isize = match idx.index_type() {
                gltf::accessor::sparse::IndexType::U8 => 1u64,
                gltf::accessor::sparse::IndexType::U16 => 2,
                gltf::accessor::sparse::IndexType::U32 => 4,
            };
            let iview = idx.view();
            if idx.offset() as u64 + n * isize > iview.length() as u64 {
                return Err(layout(
                    "accessor",
                    i,
                    "sparse indices lie past their buffer view",
                ));
            }
            let vview = sparse.values().view();
            if sparse.values().offset() as u64 + n * elem > vview.length() as u64 {
                return Err(layout(
                    "accessor",
                    i,
                    "sparse values lie past their buffer view",
                ));
            }
            // Every sparse index must address an element.
            let data = &buffers[iview.buffer().index()];
            let base = iview.offset() + idx.offset();
            for k in 0..n as usize {
                let at = base + k * isize as usize;
                let v = match isize {
                    1 => data[at] as u64,
                    2 => u16::from_le_bytes([data[at], data[at + 1]]) as u64,
                    _ => u32::from_le_bytes([data[at], data[at + 1], data[at + 2], data[at + 3]])
                        as u64,
                };
                if v >= count {
                    return Err(layout(
                        "accessor",
                        i,
                        format!("sparse index {v} is out of range (count {count})"),
                    ));
                }
            }
        }
    }
    // Bounded before anything is read: a 1 KB file once declared a
    // view-less accessor of 2e9 elements and decoded 8 GB.
    let budget = decoded_budget(input_len);
    // Three times as many elements as the most vertices a rig may have (at
    // least the default limit, so that a lower vertex limit is still the
    // one named): an index accessor has three per triangle, and a rig that
    // `subdivide` makes has twice as many triangles as vertices. What they
    // decode to is bounded by the budget below anyway.
    let max_elements = 3 * limits.vertices.max(ImportLimits::default().vertices);
    let mut decoded = 0u64;
    for acc in doc.accessors() {
        let count = acc.count() as u64;
        if count > max_elements as u64 {
            return Err(ImportError::Limit {
                limit: "accessor elements",
                value: acc.count(),
                max: max_elements,
            });
        }
        decoded += decoded_bytes(&acc);
        if decoded > budget {
            return Err(ImportError::Limit {
                limit: "decoded accessor bytes",
                value: usize::try_from(decoded).unwrap_or(usize::MAX),
                max: usize::try_from(budget).unwrap_or(usize::MAX),
            });
        }
    }
    Ok(())
}

/// Checks an attribute accessor's type before it is read (the gltf crate's
/// readers assume the spec's types and panic on others).
pub(super) fn expect_type(
    acc: &gltf::Accessor,
    what: &str,
    dims: Dimensions,
    types: &[DataType],
    normalized_ints: bool,
) -> Result<(), ImportError> {
    let dt = acc.data_type();
    let ok_type =
        types.contains(&dt) && (dt == DataType::F32 || !normalized_ints || acc.normalized());
    if acc.dimensions() != dims || !ok_type {
        return Err(layout(
            "accessor",
            acc.index(),
            format!(
                "used as {what}, but is {:?} of {:?}{}",
                acc.dimensions(),
                dt,
                if acc.normalized() {
                    " (normalized)"
                } else {
                    ""
                }
            ),
        ));
    }
    Ok(())
}

/// Checks that an attribute accessor has one element per vertex.
pub(super) fn check_count(
    acc: &gltf::Accessor,
    vcount: usize,
    what: &str,
) -> Result<(), ImportError> {
    if acc.count() != vcount {
        return Err(layout(
            "accessor",
            acc.index(),
            format!(
                "{what} has {} elements but POSITION has {vcount}",
                acc.count()
            ),
        ));
    }
    Ok(())
}
