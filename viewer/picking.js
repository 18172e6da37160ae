// Picking: a click on a view becomes a ray from the camera, which the
// view's stream casts at its latest frame on the server (the `raycast`
// message); the triangle hit is highlighted, drawn from the frames as they
// come, and the joint the server names is shown. Nothing is intersected
// here: the page only turns a click into a ray and draws the answer.

import {
  BufferAttribute, BufferGeometry, DoubleSide, DynamicDrawUsage, Mesh, MeshBasicMaterial, Vector2, Vector3,
} from './vendor/three/build/three.module.js';

/** A pointer press and release this close (px) is a click, not a drag. */
const CLICK_SLOP = 4;

/**
 * The view under the pointer and the world-space ray through it:
 * `{ view, origin, direction }`, for `views` views side by side on `canvas`.
 */
export function rayAt(camera, canvas, clientX, clientY, views) {
  const r = canvas.getBoundingClientRect();
  const w = r.width / views;
  const view = Math.min(views - 1, Math.max(0, Math.floor((clientX - r.left) / w)));
  const ndc = new Vector2(((clientX - r.left - view * w) / w) * 2 - 1, -(((clientY - r.top) / r.height) * 2 - 1));
  const origin = new Vector3().setFromMatrixPosition(camera.matrixWorld);
  const through = new Vector3(ndc.x, ndc.y, 0.5).unproject(camera);
  return { view, origin: origin.toArray(), direction: through.sub(origin).normalize().toArray() };
}

/** Calls `onClick(event)` for presses released where they started. */
export function onClicks(element, onClick) {
  let down = null;
  element.addEventListener('pointerdown', (e) => {
    // The primary button or a touch only; a second finger cancels.
    down = e.button === 0 && e.isPrimary ? { x: e.clientX, y: e.clientY } : null;
  });
  element.addEventListener('pointerup', (e) => {
    if (down && Math.hypot(e.clientX - down.x, e.clientY - down.y) <= CLICK_SLOP) onClick(e);
    down = null;
  });
}

/** One highlighted triangle in a view, its corners read from each frame. */
export class Highlight {
  constructor(scene) {
    const g = new BufferGeometry();
    g.setAttribute('position', new BufferAttribute(new Float32Array(9), 3).setUsage(DynamicDrawUsage));
    const m = new MeshBasicMaterial({ color: 0xff3355, side: DoubleSide, depthTest: false, transparent: true, opacity: 0.85 });
    this.mesh = new Mesh(g, m);
    this.mesh.frustumCulled = false;
    this.mesh.renderOrder = 10;
    this.mesh.visible = false;
    this.vertices = null;
    scene.add(this.mesh);
  }

  /** Shows the triangle with these frame vertex indices (null hides it). */
  set(vertices, positions) {
    this.vertices = vertices;
    this.mesh.visible = !!vertices;
    if (vertices && positions) this.update(positions);
  }

  /** Moves the corners to a frame's positions. */
  update(positions) {
    if (!this.vertices) return;
    const a = this.mesh.geometry.attributes.position;
    this.vertices.forEach((v, k) => a.array.set(positions.subarray(3 * v, 3 * v + 3), 3 * k));
    a.needsUpdate = true;
  }

  /** Its corners as drawn. */
  corners() {
    return Array.from(this.mesh.geometry.attributes.position.array);
  }
}
