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

/// Random byte flips and truncations of every fixture never panic.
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
            // Ok or Err are both fine; a panic fails the test.
            let _ = import(&b, &ImportLimits::default());
        }
    }
}
