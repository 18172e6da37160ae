//! A rig's centers of rotation beside it (`rig::centers`): the stored
//! `centers.bin` read back gives the same centers, bit for bit; a blob that
//! is stale, damaged or of another format is not used and the centers are
//! summed again; past the import budget the rig is kept without them, with
//! a warning, and `cor` is then 422 `method-unavailable`.

use crate::common;

use skinwire::rig::centers::{self, BlobError};
use skinwire::rig::{ImportLimits, import_stored};
use skinwire::skin::{Cancel, Method, SkinError};

fn points(rig: &skinwire::rig::Rig) -> Vec<Option<[u32; 3]>> {
    let c = rig.mesh.centers().expect("centers");
    (0..c.len())
        .map(|v| c.of(v).map(|p| p.map(f32::to_bits)))
        .collect()
}

#[test]
fn a_stored_blob_gives_the_same_centers_and_a_bad_one_is_summed_again() {
    let bytes = common::service::fixture("CesiumMan.gltf");
    let limits = ImportLimits::default();
    let rig = import_stored(&bytes, &limits, &Cancel::never(), None).unwrap();
    let blob = centers::blob(&rig).unwrap();
    let tris = centers::triangles(&rig.primitives, rig.mesh.vertex_count()).unwrap();
    let fp = centers::fingerprint(&rig.mesh, &tris);
    let n = rig.mesh.vertex_count();
    assert_eq!(blob.len(), 52 + 16 * n);
    let back = centers::decode(&blob, &fp, n).unwrap();
    assert_eq!(&back, rig.mesh.centers().unwrap());
    // Read back through import: the same bits.
    let again = import_stored(&bytes, &limits, &Cancel::never(), Some(&blob)).unwrap();
    assert_eq!(points(&again), points(&rig));
    // Another rig's blob, a cut one, a flipped flag, another format.
    let other = common::load_fixture("RiggedFigure.gltf");
    let stale = centers::blob(&other).unwrap();
    let mut flag = blob.clone();
    flag[52 + 12] ^= 0x01;
    let mut format = blob.clone();
    format[0] = b'X';
    assert_eq!(centers::decode(&stale, &fp, n), Err(BlobError::Stale));
    assert!(matches!(
        centers::decode(&blob[..blob.len() - 16], &fp, n),
        Err(BlobError::Damaged(_))
    ));
    assert!(matches!(
        centers::decode(&flag, &fp, n),
        Err(BlobError::Damaged(_))
    ));
    assert_eq!(centers::decode(&format, &fp, n), Err(BlobError::Format));
    for bad in [
        &stale[..],
        &blob[..blob.len() - 16],
        &flag[..],
        &format[..],
        &[][..],
    ] {
        let r = import_stored(&bytes, &limits, &Cancel::never(), Some(bad)).unwrap();
        assert_eq!(points(&r), points(&rig), "a bad blob was used");
    }
}

#[test]
fn past_the_budget_the_rig_has_no_centers_and_cor_is_refused() {
    let bytes = common::service::fixture("CesiumMan.gltf");
    let limits = ImportLimits {
        center_terms: 1000,
        ..Default::default()
    };
    let rig = import_stored(&bytes, &limits, &Cancel::never(), None).unwrap();
    assert!(rig.mesh.centers().is_none());
    assert!(centers::blob(&rig).is_none());
    assert!(
        rig.warnings
            .iter()
            .any(|w| w.contains("over the limit of 1000") && w.contains("\"cor\"")),
        "{:?}",
        rig.warnings
    );
    let pose = skinwire::skin::Pose::for_skeleton(rig.mesh.skeleton());
    let got = skinwire::skin::reference::deform(&rig.mesh, &pose, Method::Cor, false);
    assert!(matches!(got, Err(SkinError::NoCenters)));
    let p = skinwire::service::problem::Problem::from(SkinError::NoCenters);
    assert_eq!(p.status, 422);
    assert!(p.kind.ends_with("method-unavailable"), "{p:?}");
}
