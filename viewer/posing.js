// Swing and twist per joint, as the `delta_rotation` a pose message
// carries (the paper's T(j), applied after the joint's rest rotation, in
// the joint's own frame). Twist turns about the bone: the direction to
// the joint's first child in that frame (+Y for a leaf); the two swings
// turn about axes perpendicular to it.

import { Quaternion, Vector3 } from './vendor/three/build/three.module.js';

/** The twist axis and two swing axes of a joint, from its child's rest offset. */
export function jointAxes(childOffset) {
  const twist = childOffset && childOffset.lengthSq() > 1e-12 ? childOffset.clone().normalize() : new Vector3(0, 1, 0);
  const helper = Math.abs(twist.y) < 0.9 ? new Vector3(0, 1, 0) : new Vector3(1, 0, 0);
  const swing1 = new Vector3().crossVectors(helper, twist).normalize();
  const swing2 = new Vector3().crossVectors(twist, swing1).normalize();
  return { twist, swing1, swing2 };
}

const DEG = Math.PI / 180;

/** The delta rotation for swings and twist in degrees. */
export function deltaRotation(axes, { swing1 = 0, swing2 = 0, twist = 0 }) {
  const q = new Quaternion().setFromAxisAngle(axes.swing1, swing1 * DEG);
  q.multiply(new Quaternion().setFromAxisAngle(axes.swing2, swing2 * DEG));
  q.multiply(new Quaternion().setFromAxisAngle(axes.twist, twist * DEG));
  return q;
}

/** A `Pose` for the joints whose angles are not all zero, keyed by index. */
export function poseOf(joints) {
  const out = {};
  for (const j of joints) {
    const a = j.angles;
    if (!a.swing1 && !a.swing2 && !a.twist) continue;
    const q = deltaRotation(j.axes, a);
    out[String(j.index)] = { delta_rotation: [q.x, q.y, q.z, q.w] };
  }
  return { joints: out };
}
