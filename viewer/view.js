// One rendered view: a rig's mesh built from its stored GLB (materials,
// textures, UVs, indices), with positions and normals replaced by the
// server's frames. Nothing is skinned here: the GLB's skinned meshes
// become plain meshes, and its joints only place the gizmos.

import {
  AnimationMixer, Box3, BufferAttribute, Color, DirectionalLight, DynamicDrawUsage,
  GridHelper, HemisphereLight, Mesh, Scene, SkeletonHelper, Sphere, Vector3,
} from './vendor/three/build/three.module.js';
import { GLTFLoader } from './vendor/three/examples/jsm/loaders/GLTFLoader.js';
import { Highlight } from './picking.js';
import { jointAxes } from './posing.js';

export class View {
  constructor(name) {
    this.name = name;
    this.scene = new Scene();
    this.scene.background = new Color(0x20242b);
    this.scene.add(new HemisphereLight(0xffffff, 0x404050, 1.6));
    const sun = new DirectionalLight(0xffffff, 1.8);
    sun.position.set(3, 6, 4);
    this.scene.add(sun);
    this.parts = [];
    this.rig = null;
    this.stats = { frames: 0, byEncoding: { f32: 0, q16: 0, mq16: 0 }, lastSeq: -1, bytes: 0, latencyMs: null, errors: 0 };
    this.window = []; // [time, bytes] of frames in the last second
    this.latest = null; // the newest frame not yet drawn
    this.drawn = null; // the positions drawn now
    this.highlight = new Highlight(this.scene); // the triangle a click hit
  }

  /**
   * Builds the mesh of `rig` (its summary) from the GLB bytes, unless
   * `current()` says a newer load was asked for meanwhile; false then.
   */
  async load(rig, glb, current = () => true) {
    const gltf = await new GLTFLoader().parseAsync(glb, '');
    if (!current()) return false;
    const assoc = gltf.parser.associations;
    const skinned = [];
    const bones = [];
    gltf.scene.traverse((o) => {
      const a = assoc.get(o);
      // The rig's GLB writes its vertices in order over its meshes (one
      // per morphable mesh instance, the rest in one), then primitives.
      if (o.isMesh && a && a.meshes !== undefined) {
        skinned.push({ mesh: o, index: a.meshes, primitive: a.primitives ?? 0 });
      }
      if (a && a.nodes !== undefined && a.nodes < rig.joints.length) bones[a.nodes] = o;
    });
    skinned.sort((x, y) => x.index - y.index || x.primitive - y.primitive);
    this.clear();
    let offset = 0;
    for (const { mesh } of skinned) {
      const g = mesh.geometry;
      g.deleteAttribute('skinIndex');
      g.deleteAttribute('skinWeight');
      // The server's frames are morphed already.
      g.morphAttributes = {};
      const count = g.attributes.position.count;
      // Own arrays: the loader's may be views into the GLB's buffer.
      const pos = new BufferAttribute(new Float32Array(g.attributes.position.array), 3).setUsage(DynamicDrawUsage);
      g.setAttribute('position', pos);
      const nrm = g.attributes.normal
        ? new BufferAttribute(new Float32Array(g.attributes.normal.array), 3)
        : new BufferAttribute(new Float32Array(count * 3), 3);
      g.setAttribute('normal', nrm.setUsage(DynamicDrawUsage));
      const m = new Mesh(g, mesh.material);
      m.frustumCulled = false; // the server moves the vertices, not the node
      this.parts.push({ mesh: m, offset, count });
      offset += count;
      mesh.parent.remove(mesh);
      this.scene.add(m);
    }
    if (offset !== rig.vertex_count) {
      throw new Error(`the GLB has ${offset} vertices, the rig ${rig.vertex_count}`);
    }
    this.rig = rig;
    this.joints = rig.joints.map((j, i) => {
      const bone = bones[i];
      const child = rig.joints.find((c) => c.parent === i);
      return {
        index: i,
        name: j.name,
        bone,
        rest: bone ? bone.quaternion.clone() : null,
        axes: jointAxes(child && bones[child.index] ? bones[child.index].position : null),
        angles: { swing1: 0, swing2: 0, twist: 0 },
      };
    });
    this.skeletonRoot = gltf.scene;
    this.scene.add(gltf.scene);
    this.gizmos = new SkeletonHelper(gltf.scene);
    this.gizmos.material.depthTest = false;
    this.scene.add(this.gizmos);
    this.clips = gltf.animations;
    this.mixer = new AnimationMixer(gltf.scene);
    // The GLB's vertices are in the mesh's own space, the server's frames
    // in the scene's: the camera and the grid follow the first frame.
    this.fitted = false;
    this.grid = new GridHelper(1, 20, 0x667080, 0x3a404a);
    this.scene.add(this.grid);
    return true;
  }

  clear() {
    for (const p of this.parts) {
      this.scene.remove(p.mesh);
      p.mesh.geometry.dispose();
    }
    this.parts = [];
    this.drawn = null;
    this.highlight.set(null);
    for (const o of [this.gizmos, this.skeletonRoot, this.grid]) if (o) this.scene.remove(o);
    this.stats = { frames: 0, byEncoding: { f32: 0, q16: 0, mq16: 0 }, lastSeq: -1, bytes: 0, latencyMs: null, errors: 0 };
    this.window = [];
  }

  /** Poses the gizmo bones: rest × delta per joint, or a clip at `time`. */
  poseGizmos(deltaOf, clip = null, time = 0) {
    if (!this.joints) return;
    if (clip !== null && this.clips[clip]) {
      const action = this.mixer.clipAction(this.clips[clip]);
      action.play();
      action.time = time;
      this.mixer.update(0);
    } else {
      this.mixer.stopAllAction();
      for (const j of this.joints) if (j.bone) j.bone.quaternion.copy(j.rest).multiply(deltaOf(j));
    }
    this.skeletonRoot.updateMatrixWorld(true);
  }

  /** Takes a decoded frame; it is drawn on the next animation frame. */
  receive(frame) {
    if (!this.rig || frame.count !== this.rig.vertex_count) {
      this.stats.errors++;
      return;
    }
    const now = performance.now();
    this.stats.frames++;
    this.stats.byEncoding[frame.encoding]++;
    this.stats.lastSeq = frame.seq;
    this.stats.bytes += frame.bytes;
    this.window.push([now, frame.bytes]);
    this.latest = frame;
    if (!this.fitted) this.fit(frame.positions);
  }

  /** Bounds, grid and `onFit` from a frame's positions. */
  fit(positions) {
    const box = new Box3();
    const v = new Vector3();
    for (let i = 0; i < positions.length; i += 3) box.expandByPoint(v.fromArray(positions, i));
    if (box.isEmpty()) return;
    this.fitted = true;
    this.bounds = box.getBoundingSphere(new Sphere());
    this.grid.scale.setScalar(Math.max(this.bounds.radius * 4, 1e-3));
    this.grid.position.set(this.bounds.center.x, box.min.y, this.bounds.center.z);
    this.onFit?.(this);
  }

  /** Copies the newest frame into the meshes; true if there was one. */
  upload() {
    const f = this.latest;
    if (!f) return false;
    this.latest = null;
    for (const p of this.parts) {
      const g = p.mesh.geometry;
      g.attributes.position.array.set(f.positions.subarray(3 * p.offset, 3 * (p.offset + p.count)));
      g.attributes.position.needsUpdate = true;
      if (f.normals) {
        g.attributes.normal.array.set(f.normals.subarray(3 * p.offset, 3 * (p.offset + p.count)));
        g.attributes.normal.needsUpdate = true;
      }
    }
    this.drawn = f.positions;
    this.highlight.update(f.positions);
    this.drawnSentAt = f.sentAt;
    return true;
  }

  /** Frames/s and bytes/s over the last second. */
  rates(now = performance.now()) {
    while (this.window.length && now - this.window[0][0] > 1000) this.window.shift();
    return { fps: this.window.length, bytesPerSecond: this.window.reduce((s, w) => s + w[1], 0) };
  }

  set gizmosVisible(on) {
    if (this.gizmos) this.gizmos.visible = on;
  }
}

/** Puts `sphere` in the camera's view at its current aspect. */
export function frame(camera, controls, sphere) {
  const r = Math.max(sphere.radius, 1e-3);
  const vfov = (camera.fov * Math.PI) / 180;
  const hfov = 2 * Math.atan(Math.tan(vfov / 2) * camera.aspect);
  const dist = (1.1 * r) / Math.sin(Math.min(vfov, hfov) / 2);
  camera.near = r / 100;
  camera.far = r * 100;
  camera.position.copy(sphere.center).add(new Vector3(0.3, 0.35, 1).normalize().multiplyScalar(dist));
  camera.updateProjectionMatrix();
  controls.target.copy(sphere.center);
  controls.update();
}
