//! The malformed-input corpus (`tests/fixtures/bad/`, made by `make.py`
//! there): each file gets its own, specific error, and none panics.

use skinwire::rig::{ImportError, ImportLimits, import};

fn import_bad(name: &str) -> ImportError {
    let path = format!("{}/tests/fixtures/bad/{name}", env!("CARGO_MANIFEST_DIR"));
    let bytes = std::fs::read(&path).unwrap();
    match import(&bytes, &ImportLimits::default()) {
        Ok(_) => panic!("{name} imported, but it is malformed"),
        Err(e) => {
            println!("{name}: {e}");
            e
        }
    }
}

fn message(name: &str) -> String {
    import_bad(name).to_string()
}

#[test]
fn truncated_glb() {
    assert!(matches!(
        import_bad("truncated.glb"),
        ImportError::Container(_)
    ));
    assert!(message("truncated.glb").contains("the header says 11048 bytes, the file has 5000"));
}

#[test]
fn wrong_magic() {
    let e = import_bad("wrong-magic.glb");
    assert!(matches!(e, ImportError::Json(_)), "{e:?}");
    assert!(e.to_string().contains("neither a GLB"));
}

#[test]
fn chunk_length_past_the_end() {
    let m = message("chunk-past-end.glb");
    assert!(m.contains("GLB chunk 0 claims 2147483632 bytes"), "{m}");
    assert!(m.contains("past the end"), "{m}");
}

#[test]
fn invalid_json() {
    assert!(matches!(
        import_bad("invalid-json.gltf"),
        ImportError::Json(_)
    ));
}

#[test]
fn external_uris_are_refused_with_the_fix() {
    for (file, kind, uri) in [
        ("external-uri.gltf", "external file", "SimpleSkin.bin"),
        ("file-uri.gltf", "a file:// URI", "file:///etc/passwd"),
        (
            "dotdot-uri.gltf",
            "a path outside the upload",
            "../../secret.bin",
        ),
    ] {
        match import_bad(file) {
            ImportError::ExternalUri {
                what: "buffer",
                index: 0,
                kind: k,
                uri: u,
            } => {
                assert_eq!((k, u.as_str()), (kind, uri), "{file}");
            }
            other => panic!("{file}: {other:?}"),
        }
    }
    assert_eq!(
        message("external-uri.gltf"),
        "buffer 0 refers to external file \"SimpleSkin.bin\"; upload a GLB or embed the buffers as data: URIs"
    );
}

#[test]
fn accessor_past_its_buffer_view() {
    match import_bad("accessor-past-buffer.gltf") {
        ImportError::Layout {
            what: "accessor",
            index: 1,
            reason,
        } => {
            assert!(
                reason.contains("10 elements need 220 bytes, but buffer view 1 has 120"),
                "{reason}"
            );
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn huge_accessor_count() {
    match import_bad("huge-accessor-count.gltf") {
        ImportError::Layout {
            what: "accessor",
            index: 1,
            reason,
        } => {
            assert!(
                reason.contains("4000000000 elements need 48000000000 bytes"),
                "{reason}"
            );
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn sparse_accessor_with_count_zero() {
    match import_bad("sparse-count-zero.gltf") {
        ImportError::Layout {
            what: "accessor",
            index: 1,
            reason,
        } => assert!(reason.contains("sparse.count is 0")),
        other => panic!("{other:?}"),
    }
}

#[test]
fn node_cycle() {
    match import_bad("node-cycle.gltf") {
        ImportError::Hierarchy(m) => {
            assert!(m.contains("cycle") || m.contains("two parents"), "{m}")
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn node_with_two_parents() {
    match import_bad("two-parents.gltf") {
        ImportError::Hierarchy(m) => assert_eq!(m, "node 2 has two parents, nodes 1 and 3"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn joint_index_out_of_range() {
    let m = message("joint-index-out-of-range.gltf");
    assert!(
        m.contains("vertex 0 names joint 7, but skin 0 has 2 joints"),
        "{m}"
    );
}

#[test]
fn nan_in_an_inverse_bind_matrix() {
    match import_bad("nan-ibm.gltf") {
        ImportError::Skin(skinwire::skin::SkinError::NonFiniteJoint { what, .. }) => {
            assert_eq!(what, "inverse bind matrix")
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn skin_joint_not_in_the_scene() {
    assert_eq!(
        message("skin-joint-not-in-scene.gltf"),
        "skin 0: joint 2 (node 3) is not in the scene"
    );
}

/// Every limit error names its limit.
#[test]
fn limits_are_named() {
    let bytes = std::fs::read(format!(
        "{}/tests/fixtures/CesiumMan.gltf",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let cases: [(&str, ImportLimits); 5] = [
        (
            "vertices",
            ImportLimits {
                vertices: 1000,
                ..Default::default()
            },
        ),
        (
            "joints",
            ImportLimits {
                joints: 10,
                ..Default::default()
            },
        ),
        (
            "influences",
            ImportLimits {
                influences: 2,
                ..Default::default()
            },
        ),
        (
            "nodes",
            ImportLimits {
                nodes: 5,
                ..Default::default()
            },
        ),
        (
            "depth",
            ImportLimits {
                depth: 3,
                ..Default::default()
            },
        ),
    ];
    for (name, limits) in cases {
        match import(&bytes, &limits) {
            Err(ImportError::Limit { limit, .. }) => assert_eq!(limit, name),
            other => panic!("{name}: {other:?}"),
        }
    }
    let e = import(&bytes, &cases[0].1).unwrap_err().to_string();
    assert_eq!(
        e,
        "the rig has 3273 vertices, over the limit of 1000 (limit \"vertices\")"
    );
}

/// Random byte flips and truncations of every fixture import or are refused
/// with a typed error: none panics (which the importer reports as
/// `Internal`, so that is a failure here too).
#[test]
fn mangled_fixtures_never_panic() {
    let dir = format!("{}/tests/fixtures", env!("CARGO_MANIFEST_DIR"));
    let mut rng = 0x1234_5678_9ABC_DEF0u64;
    let mut next = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    let (mut imported, mut refused) = (0, 0);
    for name in ["SimpleSkin.gltf", "RiggedSimple.glb", "RiggedFigure.gltf"] {
        let good = std::fs::read(format!("{dir}/{name}")).unwrap();
        for _ in 0..300 {
            let mut b = good.clone();
            match next() % 3 {
                0 => b.truncate((next() as usize) % good.len()),
                _ => {
                    for _ in 0..1 + next() % 8 {
                        let at = (next() as usize) % b.len();
                        b[at] = next() as u8;
                    }
                }
            }
            // Ok or a typed error; never a panic, which the importer
            // would report as `Internal` (a bug to fix, not an answer).
            match import(&b, &ImportLimits::default()) {
                Ok(_) => imported += 1,
                Err(skinwire::rig::ImportError::Internal(m)) => {
                    panic!("{name}: a mutation panicked inside the importer: {m}")
                }
                Err(_) => refused += 1,
            }
        }
    }
    println!("{imported} mutations imported, {refused} refused");
    assert!(
        refused > 300,
        "only {refused} of 900 mutations were refused"
    );
}

fn simple_skin_json() -> serde_json::Value {
    let path = format!(
        "{}/tests/fixtures/SimpleSkin.gltf",
        env!("CARGO_MANIFEST_DIR")
    );
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

/// Issue 10, finding 1: an animation input accessor without a buffer view,
/// one sparse element and a count of 2e8 decoded 0.8 GB over 3 s (2e9: 7.8
/// GB, 33 s). Counts are now bounded before anything is read: a 422 in
/// milliseconds, with flat memory.
#[test]
fn a_viewless_sparse_accessor_with_a_huge_count_is_refused_before_reading() {
    let mut j = simple_skin_json();
    let accessors = j["accessors"].as_array_mut().unwrap();
    accessors.push(serde_json::json!({
        "count": 200_000_000u64,
        "type": "SCALAR",
        "componentType": 5126,
        "sparse": {
            "count": 1,
            "indices": {"bufferView": 0, "componentType": 5121},
            "values": {"bufferView": 0}
        }
    }));
    let huge = accessors.len() - 1;
    j["animations"][0]["samplers"][0]["input"] = serde_json::json!(huge);
    let bytes = serde_json::to_vec(&j).unwrap();
    let start = std::time::Instant::now();
    let e = import(&bytes, &ImportLimits::default()).unwrap_err();
    let took = start.elapsed();
    println!("{e} ({took:?})");
    assert!(
        matches!(
            e,
            ImportError::Limit {
                limit: "accessor elements",
                value: 200_000_000,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(took < std::time::Duration::from_millis(500), "{took:?}");
}

/// Issue 10, finding 1: accessors that each fit but together decode to far
/// more than the file holds (many view-less accessors) are refused too.
#[test]
fn accessors_that_together_decode_past_the_budget_are_refused() {
    let mut j = simple_skin_json();
    let accessors = j["accessors"].as_array_mut().unwrap();
    for _ in 0..40 {
        accessors.push(serde_json::json!({
            "count": 4_000_000, "type": "VEC4", "componentType": 5126,
            "sparse": {"count": 1, "indices": {"bufferView": 0, "componentType": 5121}, "values": {"bufferView": 0}}
        }));
    }
    let e = import(&serde_json::to_vec(&j).unwrap(), &ImportLimits::default()).unwrap_err();
    assert!(
        matches!(
            e,
            ImportError::Limit {
                limit: "decoded accessor bytes",
                ..
            }
        ),
        "{e:?}"
    );
}

/// Issue 10, finding 1: every URI-less buffer was another copy of the BIN
/// chunk; only buffer 0 may be it.
#[test]
fn a_second_uri_less_buffer_is_refused() {
    let path = format!(
        "{}/tests/fixtures/RiggedSimple.glb",
        env!("CARGO_MANIFEST_DIR")
    );
    let glb = std::fs::read(path).unwrap();
    let chunks = skinwire::rig::glb::split(&glb).unwrap();
    let mut j: serde_json::Value = serde_json::from_slice(chunks.json).unwrap();
    let len = j["buffers"][0]["byteLength"].clone();
    for _ in 0..3 {
        j["buffers"]
            .as_array_mut()
            .unwrap()
            .push(serde_json::json!({"byteLength": len}));
    }
    let bin = chunks.bin.unwrap().to_vec();
    let bytes = skinwire::rig::glb::write(&serde_json::to_vec(&j).unwrap(), &bin);
    let e = import(&bytes, &ImportLimits::default()).unwrap_err();
    assert!(
        e.to_string()
            .contains("only buffer 0 may refer to the GLB BIN chunk"),
        "{e}"
    );
}

/// Issue 10, finding 1: images that name one buffer view again and again
/// each copied it; together they may hold no more than the upload.
#[test]
fn images_repeating_one_buffer_view_are_bounded() {
    let path = format!(
        "{}/tests/fixtures/RiggedSimple.glb",
        env!("CARGO_MANIFEST_DIR")
    );
    let glb = std::fs::read(path).unwrap();
    let chunks = skinwire::rig::glb::split(&glb).unwrap();
    let mut j: serde_json::Value = serde_json::from_slice(chunks.json).unwrap();
    // The largest view, named by many images.
    let views = j["bufferViews"].as_array().unwrap();
    let (big, _) = views
        .iter()
        .enumerate()
        .max_by_key(|(_, v)| v["byteLength"].as_u64().unwrap())
        .unwrap();
    let images: Vec<serde_json::Value> = (0..2000)
        .map(|_| serde_json::json!({"bufferView": big, "mimeType": "image/png"}))
        .collect();
    j["images"] = serde_json::json!(images);
    let bin = chunks.bin.unwrap().to_vec();
    let bytes = skinwire::rig::glb::write(&serde_json::to_vec(&j).unwrap(), &bin);
    let e = import(&bytes, &ImportLimits::default()).unwrap_err();
    assert!(
        matches!(
            e,
            ImportError::Limit {
                limit: "image bytes",
                ..
            }
        ),
        "{e:?}"
    );
}

/// Issue 10, finding 1: many channels naming one large key accessor each
/// decoded it again. The keys all channels decode are bounded together.
#[test]
fn channels_repeating_one_key_accessor_are_bounded() {
    let mut j = simple_skin_json();
    let accessors = j["accessors"].as_array_mut().unwrap();
    // 20k keys (80 KB of times, 320 KB of rotations): under the budget
    // (1 MiB beyond four times the file) once, a hundred times over it.
    accessors.push(serde_json::json!({
        "count": 20_000, "type": "SCALAR", "componentType": 5126,
        "sparse": {"count": 1, "indices": {"bufferView": 0, "componentType": 5121}, "values": {"bufferView": 0}}
    }));
    accessors.push(serde_json::json!({
        "count": 20_000, "type": "VEC4", "componentType": 5126,
        "sparse": {"count": 1, "indices": {"bufferView": 0, "componentType": 5121}, "values": {"bufferView": 0}}
    }));
    let n = accessors.len();
    let anim = &mut j["animations"][0];
    anim["samplers"] = serde_json::json!([{"input": n - 2, "output": n - 1}]);
    let target = anim["channels"][0]["target"].clone();
    anim["channels"] = serde_json::json!(
        (0..100)
            .map(|_| serde_json::json!({"sampler": 0, "target": target}))
            .collect::<Vec<_>>()
    );
    let start = std::time::Instant::now();
    let e = import(&serde_json::to_vec(&j).unwrap(), &ImportLimits::default()).unwrap_err();
    println!("{e} ({:?})", start.elapsed());
    assert!(
        matches!(
            e,
            ImportError::Limit {
                limit: "decoded animation bytes",
                ..
            }
        ),
        "{e:?}"
    );
}

/// Every input the fuzzers found (`fuzz/README.md`) is refused with a
/// typed error: none reaches the `catch_unwind` backstop (`Internal`).
#[test]
fn fuzz_findings_are_refused_without_a_panic() {
    let dir = format!(
        "{}/tests/fixtures/fuzz/import_rig",
        env!("CARGO_MANIFEST_DIR")
    );
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let bytes = std::fs::read(&path).unwrap();
        match import(&bytes, &ImportLimits::default()) {
            Err(skinwire::rig::import::ImportError::Internal(m)) => {
                panic!("{}: reached the panic backstop: {m}", path.display())
            }
            Err(_) => seen += 1,
            Ok(_) => panic!("{}: a fuzz finding imported", path.display()),
        }
    }
    assert!(seen >= 1, "no findings in {dir}");
}
