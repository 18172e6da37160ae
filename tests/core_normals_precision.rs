//! Issue 11's question: on random 1M-vertex meshes the fast kernels'
//! normals differed from the scalar reference by 2e-5 to 5e-5 for K = 2
//! and 4. Which is off? Both are compared here with the normals computed
//! in f64 from the same f32 skinning matrices (blend, cofactor matrix,
//! normalise): the bound the tests hold is stated from that.

use glam::{DMat3, DVec3};
use skinwire::procedural::MeshKind;
use skinwire::skin::{
    DeformOptions, Frame, JointCache, LbsPath, Method, Pose, Threads, deform_with, reference,
};

#[test]
fn lbs_normals_of_kernels_and_reference_against_f64() {
    let n = 200_000;
    for k in [2, 4] {
        let mesh = MeshKind::Random.build(n, 64, k).unwrap();
        let skel = mesh.skeleton();
        let mut pose = Pose::for_skeleton(skel);
        for j in skel.joints() {
            let a = 0.3 + 0.07 * (j.get() % 11) as f32;
            let raw = skinwire::skin::pose::RawJointPose {
                delta_rotation: Some(
                    glam::Quat::from_rotation_z(a)
                        .mul_quat(glam::Quat::from_rotation_y(0.6 * a))
                        .to_array(),
                ),
                ..Default::default()
            };
            pose.set_raw(skel, &j.get().to_string(), &raw).unwrap();
        }
        let mut cache = JointCache::new(skel);
        let mut frame = Frame::new(n, true);
        let opts = DeformOptions {
            threads: Threads::Single,
            path: Some(LbsPath::PerVertex),
            ..DeformOptions::default()
        };
        deform_with(&mesh, &pose, Method::Lbs, &mut cache, &mut frame, opts).unwrap();
        let fast = frame.normals().unwrap();
        let refr = reference::deform(&mesh, &pose, Method::Lbs, true).unwrap();
        let refn = refr.normals.unwrap();
        let (mut worst_fast, mut worst_ref, mut worst_cond) = (0f64, 0f64, 0f64);
        let bind_normals = mesh.normals().unwrap();
        for v in 0..n {
            let mut m = DMat3::ZERO;
            for (j, w) in mesh.influences().vertex(v) {
                let s = cache.skinning_matrix(j);
                let s3 = DMat3::from_cols(
                    s.x_axis.truncate().as_dvec3(),
                    s.y_axis.truncate().as_dvec3(),
                    s.z_axis.truncate().as_dvec3(),
                );
                m += s3 * f64::from(w);
            }
            let truth =
                (m.inverse().transpose() * DVec3::from(bind_normals[v].map(f64::from))).normalize();
            let d = |p: [f32; 3]| (DVec3::from(p.map(f64::from)) - truth).length();
            worst_fast = worst_fast.max(d(fast[v]));
            worst_ref = worst_ref.max(d(refn[v]));
            // How ill-conditioned the blend is: |M| |M^-1| (Frobenius).
            let cond = frobenius(m) * frobenius(m.inverse());
            worst_cond = worst_cond.max(cond);
        }
        println!(
            "K={k}: worst normal error against f64: kernel {worst_fast:.2e}, reference {worst_ref:.2e}; \
             worst condition number of a blend {worst_cond:.1}"
        );
        // A blend of four random joints' matrices can be nearly singular
        // (condition number in the thousands here), and f32 cofactors of it
        // lose about that factor of f32's precision: the error follows the
        // conditioning, for the kernel and the reference alike (measured:
        // kernel 5.0e-6 and 2.2e-5, reference 2.5e-6 and 1.3e-5, for
        // condition numbers 552 and 3076). The bound: a quarter of
        // epsilon times the worst condition number.
        let bound = f64::from(f32::EPSILON) * worst_cond.max(1.0) / 4.0;
        assert!(worst_fast <= bound, "kernel {worst_fast:e} over {bound:e}");
        assert!(worst_ref <= bound, "reference {worst_ref:e} over {bound:e}");
    }
}

fn frobenius(m: DMat3) -> f64 {
    (m.x_axis.length_squared() + m.y_axis.length_squared() + m.z_axis.length_squared()).sqrt()
}
