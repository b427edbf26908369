// The three.js view: the surrogate's body drawn from the model's geometry (links from each point to
// its parent, joints, a fixed root drawn as the bar it hangs from, a moving root as a block, the
// trace of every end point), one body per hypothesis, and beside it a glTF scene with its animation.
// The model's plane (x right, y up) is the x-y plane, seen from +z, as glTF and docs/motion.md have it.
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { COLOURS } from "./plot.mjs";

const LINK = 0x1f4e79;
const JOINT = 0xe67e22;
const BAR = 0x555555;
const TRACE = 0x2e86c1;
const OTHER_OPACITY = 0.28;
// a root that moves less than this (relative to the body's size) over the motion is fixed: the bar
const FIXED = 1e-9;

// The skeleton's leaves (end points, traced) and roots (fixed: the bar; moving: a block).
function structure(parents) {
  const leaves = parents.map((_, i) => i).filter((i) => !parents.includes(i));
  const roots = parents.map((p, i) => (p < 0 ? i : -1)).filter((i) => i >= 0);
  return { leaves, roots };
}

// (K, F, P, 3) float positions from points data (dims [K, F, P, dim], dim 2 or 3).
function point(data, dims, k, f, p) {
  const [, F, P, dim] = dims;
  const at = ((k * F + f) * P + p) * dim;
  return [data[at], data[at + 1], dim > 2 ? data[at + 2] : 0];
}

export class Viewport {
  constructor(canvas) {
    this.canvas = canvas;
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: true });
    this.renderer.setPixelRatio(window.devicePixelRatio || 1);
    this.renderer.setClearColor(0xf7f7f4, 1);
    this.scene = new THREE.Scene();
    this.camera = new THREE.OrthographicCamera(-1, 1, 1, -1, -100, 100);
    this.camera.position.set(0, 0, 10);
    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.enableDamping = false;
    this.scene.add(new THREE.AmbientLight(0xffffff, 1.4));
    const sun = new THREE.DirectionalLight(0xffffff, 1.6);
    sun.position.set(2, 3, 6);
    this.scene.add(sun);
    this.surrogateGroup = new THREE.Group();
    this.gltfGroup = new THREE.Group();
    this.scene.add(this.surrogateGroup, this.gltfGroup);
    this.body = null; // the surrogate's drawn body
    this.gltf = null; // {scene, mixer, action, clip, box}
    this.layoutMode = "side";
    this.resize();
    new ResizeObserver(() => {
      this.resize();
      this.render();
    }).observe(canvas);
  }

  resize() {
    const width = Math.max(1, this.canvas.clientWidth);
    const height = Math.max(1, this.canvas.clientHeight);
    this.renderer.setSize(width, height, false);
    this.aspect = width / height;
    if (this.view) this.fit();
  }

  // ---- the surrogate's body ------------------------------------------------------------------
  clearBody() {
    if (!this.body) return;
    this.surrogateGroup.traverse((o) => {
      o.geometry?.dispose();
      o.material?.dispose();
    });
    this.surrogateGroup.clear();
    this.body = null;
  }

  // geometry: {pointNames, parents}; motion: {data, dims [K, F, P, dim]} points over the whole motion;
  // selected: the hypothesis drawn opaque
  setBody(geometry, motion, selected = 0) {
    this.clearBody();
    const { parents } = geometry;
    const [K, F, P] = motion.dims;
    const { leaves, roots } = structure(parents);
    const box = new THREE.Box3();
    for (let k = 0; k < K; k += 1) {
      for (let f = 0; f < F; f += 1) {
        for (let p = 0; p < P; p += 1) box.expandByPoint(new THREE.Vector3(...point(motion.data, motion.dims, k, f, p)));
      }
    }
    const size = Math.max(box.max.x - box.min.x, box.max.y - box.min.y, 1e-6);
    const radius = 0.022 * size;
    const fixed = roots.filter((r) => {
      let spread = 0;
      const [x0, y0, z0] = point(motion.data, motion.dims, 0, 0, r);
      for (let k = 0; k < K; k += 1) {
        for (let f = 0; f < F; f += 1) {
          const [x, y, z] = point(motion.data, motion.dims, k, f, r);
          spread = Math.max(spread, Math.abs(x - x0), Math.abs(y - y0), Math.abs(z - z0));
        }
      }
      return spread <= FIXED * Math.max(1, size);
    });
    const bodies = [];
    const cylinder = new THREE.CylinderGeometry(1, 1, 1, 16);
    const sphere = new THREE.SphereGeometry(1, 20, 14);
    const cube = new THREE.BoxGeometry(1, 1, 1);
    for (let k = 0; k < K; k += 1) {
      const opacity = k === selected ? 1 : OTHER_OPACITY;
      const material = (color) =>
        new THREE.MeshStandardMaterial({ color, roughness: 0.6, transparent: opacity < 1, opacity, depthWrite: opacity === 1 });
      const links = parents.map((parent) => {
        if (parent < 0) return null;
        const mesh = new THREE.Mesh(cylinder, material(LINK));
        mesh.scale.set(radius, 1, radius);
        this.surrogateGroup.add(mesh);
        return mesh;
      });
      const joints = parents.map((parent, i) => {
        if (fixed.includes(i)) return null;
        const moving = parent < 0;
        const mesh = new THREE.Mesh(moving ? cube : sphere, material(moving ? BAR : JOINT));
        mesh.scale.setScalar(moving ? 3.2 * radius : 1.7 * radius);
        this.surrogateGroup.add(mesh);
        return mesh;
      });
      const traces = leaves.map((leaf) => {
        const positions = new Float32Array((F + 1) * 3);
        for (let f = 0; f < F; f += 1) positions.set(point(motion.data, motion.dims, k, f, leaf), f * 3);
        const geometryLine = new THREE.BufferGeometry();
        geometryLine.setAttribute("position", new THREE.BufferAttribute(positions, 3));
        geometryLine.setDrawRange(0, 0);
        const line = new THREE.Line(
          geometryLine,
          new THREE.LineBasicMaterial({ color: TRACE, transparent: true, opacity: k === selected ? 0.75 : 0.25 }),
        );
        this.surrogateGroup.add(line);
        return { leaf, line, positions };
      });
      bodies.push({ links, joints, traces });
    }
    for (const r of fixed) {
      const [x, y, z] = point(motion.data, motion.dims, 0, 0, r);
      const bar = new THREE.Mesh(cylinder, new THREE.MeshStandardMaterial({ color: BAR, roughness: 0.5 }));
      bar.scale.set(radius * 0.9, 0.7 * size, radius * 0.9);
      bar.rotation.z = Math.PI / 2;
      bar.position.set(x, y, z - 1.5 * radius);
      this.surrogateGroup.add(bar);
    }
    box.expandByScalar(0.06 * size + 2 * radius);
    this.body = { parents, bodies, box, radius, frames: F, fixedRoots: fixed, leaves };
    this.fit(true);
  }

  // A model without geometry: every coordinate a bead on its own horizontal rail (x = its value,
  // one shared scale), top to bottom in Q order. motion: {position (K * F * D), K, F, D}.
  setRails(motion, selected = 0) {
    this.clearBody();
    const { K, F, D, position } = motion;
    let low = Infinity;
    let high = -Infinity;
    for (const v of position) {
      low = Math.min(low, v);
      high = Math.max(high, v);
    }
    const size = Math.max(high - low, 1e-6);
    const spacing = 0.35 * size;
    const radius = 0.03 * size;
    const cylinder = new THREE.CylinderGeometry(1, 1, 1, 12);
    const sphere = new THREE.SphereGeometry(1, 20, 14);
    for (let d = 0; d < D; d += 1) {
      const rail = new THREE.Mesh(cylinder, new THREE.MeshStandardMaterial({ color: BAR, roughness: 0.5 }));
      rail.scale.set(0.25 * radius, size * 1.1, 0.25 * radius);
      rail.rotation.z = Math.PI / 2;
      rail.position.set((low + high) / 2, -d * spacing, -radius);
      this.surrogateGroup.add(rail);
    }
    const beads = [];
    for (let k = 0; k < K; k += 1) {
      const opacity = k === selected ? 1 : OTHER_OPACITY;
      beads.push(
        [...Array(D).keys()].map((d) => {
          const material = new THREE.MeshStandardMaterial({ color: COLOURS[d % COLOURS.length], transparent: opacity < 1, opacity });
          const bead = new THREE.Mesh(sphere, material);
          bead.scale.setScalar(radius);
          bead.position.set(position[k * F * D + d], -d * spacing, 0);
          this.surrogateGroup.add(bead);
          return bead;
        }),
      );
    }
    const box = new THREE.Box3(new THREE.Vector3(low - 0.1 * size, -(D - 1) * spacing - 2 * radius, 0), new THREE.Vector3(high + 0.1 * size, 2 * radius, 0));
    this.body = { rails: true, beads, box, D };
    this.fit(true);
  }

  // values: (K * D) the coordinates now
  updateRails(values) {
    if (!this.body?.rails) return;
    const { beads, D } = this.body;
    beads.forEach((row, k) => row.forEach((bead, d) => (bead.position.x = values[k * D + d])));
  }

  // now: {data, dims [K, 1, P, dim]} the points at the current time; shown: dense frames already passed
  updateBody(now, shown) {
    if (!this.body || this.body.rails) return;
    const up = new THREE.Vector3(0, 1, 0);
    const a = new THREE.Vector3();
    const b = new THREE.Vector3();
    this.body.bodies.forEach((body, k) => {
      const at = (p) => point(now.data, now.dims, k, 0, p);
      body.links.forEach((mesh, i) => {
        if (!mesh) return;
        a.set(...at(this.body.parents[i]));
        b.set(...at(i));
        const length = a.distanceTo(b);
        mesh.position.copy(a).add(b).multiplyScalar(0.5);
        mesh.scale.y = Math.max(length, 1e-9);
        if (length > 0) mesh.quaternion.setFromUnitVectors(up, b.clone().sub(a).divideScalar(length));
      });
      body.joints.forEach((mesh, i) => mesh?.position.set(...at(i)));
      body.traces.forEach(({ leaf, line, positions }) => {
        const count = Math.min(shown, this.body.frames);
        positions.set(at(leaf), count * 3);
        line.geometry.attributes.position.needsUpdate = true;
        line.geometry.setDrawRange(0, count + 1);
      });
    });
  }

  // ---- a glTF scene ---------------------------------------------------------------------------
  clearGltf() {
    if (!this.gltf) return;
    this.gltf.mixer.stopAllAction();
    this.gltfGroup.traverse((o) => {
      o.geometry?.dispose();
      o.material?.dispose();
    });
    this.gltfGroup.clear();
    this.gltf = null;
    this.fit(true);
  }

  // gltf: what GLTFLoader gives; its first animation is played (scrubbed by setGltfTime)
  setGltf(gltf) {
    this.clearGltf();
    const root = gltf.scene;
    this.gltfGroup.add(root);
    const mixer = new THREE.AnimationMixer(root);
    const clip = gltf.animations[0] || null;
    const action = clip ? mixer.clipAction(clip) : null;
    action?.play();
    // the box the animation sweeps, from the scene at 61 times
    const box = new THREE.Box3();
    const samples = clip ? 61 : 1;
    for (let i = 0; i < samples; i += 1) {
      if (action) {
        action.time = clip.duration * (samples > 1 ? i / (samples - 1) : 0);
        mixer.update(0);
      }
      root.updateMatrixWorld(true);
      box.expandByObject(root);
    }
    if (box.isEmpty()) box.set(new THREE.Vector3(-1, -1, 0), new THREE.Vector3(1, 1, 0));
    this.gltf = { root, mixer, clip, action, box, duration: clip ? clip.duration : 0 };
    this.setGltfTime(0);
    this.fit(true);
  }

  // the glTF animation at `seconds` from its first keyframe (clamped to the clip)
  setGltfTime(seconds) {
    if (!this.gltf?.action) return;
    const { action, mixer, duration } = this.gltf;
    action.time = Math.min(Math.max(seconds, 0), duration);
    mixer.update(0); // evaluates the clip at action.time exactly (no loop wrapping at zero delta)
  }

  // every animated node's local rotation about +z, [name, angle] (radians, in (-2 pi, 2 pi])
  gltfAngles() {
    const out = {};
    if (!this.gltf?.clip) return out;
    for (const track of this.gltf.clip.tracks) {
      if (!track.name.endsWith(".quaternion")) continue;
      const name = track.name.slice(0, -".quaternion".length);
      const node = this.gltf.root.getObjectByName(name);
      if (node) out[node.name] = 2 * Math.atan2(node.quaternion.z, node.quaternion.w);
    }
    return out;
  }

  // ---- camera ---------------------------------------------------------------------------------
  setLayout(mode) {
    this.layoutMode = mode;
    this.fit(true);
  }

  // place the glTF scene beside the body (or on it) and fit the camera to both
  fit(resetView = false) {
    const box = new THREE.Box3();
    if (this.body) box.union(this.body.box);
    if (this.gltf) {
      const g = this.gltf.box.clone();
      let dx = 0;
      if (this.body && this.layoutMode === "side") {
        dx = this.body.box.max.x - g.min.x + 0.15 * (this.body.box.max.x - this.body.box.min.x);
      } else if (this.body) {
        dx = 0;
      }
      this.gltfGroup.position.set(dx, 0, 0);
      g.translate(new THREE.Vector3(dx, 0, 0));
      box.union(g);
    }
    if (box.isEmpty()) box.set(new THREE.Vector3(-1, -1, 0), new THREE.Vector3(1, 1, 0));
    const centre = box.getCenter(new THREE.Vector3());
    let halfWidth = (box.max.x - box.min.x) / 2;
    let halfHeight = (box.max.y - box.min.y) / 2;
    halfWidth = Math.max(halfWidth, halfHeight * this.aspect) * 1.08;
    halfHeight = halfWidth / this.aspect;
    this.view = { centre, halfWidth, halfHeight };
    const camera = this.camera;
    camera.left = -halfWidth;
    camera.right = halfWidth;
    camera.top = halfHeight;
    camera.bottom = -halfHeight;
    if (resetView) {
      camera.zoom = 1;
      camera.position.set(centre.x, centre.y, 10 + centre.z);
      this.controls.target.copy(centre);
      camera.up.set(0, 1, 0);
      camera.lookAt(centre);
    }
    camera.updateProjectionMatrix();
    this.controls.update();
  }

  render() {
    this.renderer.render(this.scene, this.camera);
  }
}
