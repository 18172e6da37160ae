//! Rigs embedded in the binary, so that `skinwire bench`, `loadtest` and
//! `soak` need no files: CesiumMan (Cesium, CC BY 4.0 with
//! the Cesium trademark terms; see `assets/LICENSES.md`).

/// The CesiumMan fixture (glTF with embedded buffers).
pub const CESIUM_MAN: &[u8] = include_bytes!("../assets/CesiumMan.gltf");
