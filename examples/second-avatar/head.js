/**
 * A second head, built here from three.js geometry: a faceted low-poly head (an icosphere) with
 * separate lips, mouth, tongue, eyes, pupils and brows, and the 52 ARKit blendshapes as morph
 * targets spread over those meshes — a different mesh and topology from the library's template,
 * posed only by ARKit weights. Nothing is downloaded.
 *
 * Every displacement is written as a function of a vertex's rest position, in head units (the
 * head is about 2 units tall, facing +z; the subject's left is +x).
 */
import * as THREE from 'three';

const SIDES = { _L: 1, _R: -1 };

/** exp(-|p - c|² / r²): how much a vertex near c takes part in a local target. */
function near(p, cx, cy, cz, r) {
  return Math.exp(-((p.x - cx) ** 2 + (p.y - cy) ** 2 + (p.z - cz) ** 2) / (r * r));
}
const smoothstep = (a, b, x) => { const t = Math.min(1, Math.max(0, (x - a) / (b - a))); return t * t * (3 - 2 * t); };

/**
 * Adds one relative morph target per entry of `targets` to `geometry`: `targets[name](p, d)` sets
 * the displacement d of the vertex at rest position p.
 */
function addTargets(geometry, targets) {
  const pos = geometry.getAttribute('position');
  const p = new THREE.Vector3();
  const d = new THREE.Vector3();
  geometry.morphAttributes.position = [];
  geometry.morphTargetsRelative = true;
  const names = Object.keys(targets);
  for (const name of names) {
    const delta = new Float32Array(pos.count * 3);
    for (let i = 0; i < pos.count; i++) {
      p.fromBufferAttribute(pos, i);
      d.set(0, 0, 0);
      targets[name](p, d);
      delta[i * 3] = d.x; delta[i * 3 + 1] = d.y; delta[i * 3 + 2] = d.z;
    }
    const attribute = new THREE.BufferAttribute(delta, 3);
    attribute.name = name;
    geometry.morphAttributes.position.push(attribute);
  }
  return names;
}

function meshWithTargets(geometry, material, targets) {
  const names = addTargets(geometry, targets);
  const mesh = new THREE.Mesh(geometry, material);
  mesh.updateMorphTargets();
  mesh.morphTargetDictionary = Object.fromEntries(names.map((n, i) => [n, i]));
  mesh.morphTargetInfluences = names.map(() => 0);
  mesh.frustumCulled = false; // targets move vertices beyond the rest bounds
  return mesh;
}

// Where the features sit on the head.
const MOUTH = { y: -0.48, z: 0.86, width: 0.24, height: 0.07 };
const EYE = { x: 0.32, y: 0.18, z: 0.76, r: 0.13 };
const BROW = { y: 0.42, z: 0.86 };

/** The jaw: below the mouth, at the front. Its weight for a vertex of the head or the mouth. */
const jawPart = (p) => smoothstep(MOUTH.y + 0.06, MOUTH.y - 0.08, p.y) * smoothstep(-0.4, 0.3, p.z);

function jawTargets(scale = 1) {
  return {
    jawOpen: (p, d) => {
      // A rotation of the lower face about a hinge behind the mouth.
      const w = jawPart(p) * scale, angle = 0.32 * w, cy = -0.2, cz = -0.15;
      const y = p.y - cy, z = p.z - cz;
      d.set(0, y * Math.cos(angle) - z * Math.sin(angle) - y, y * Math.sin(angle) + z * Math.cos(angle) - z);
    },
    jawForward: (p, d) => d.set(0, 0, 0.1 * jawPart(p) * scale),
    jawLeft: (p, d) => d.set(0.1 * jawPart(p) * scale, 0, 0),
    jawRight: (p, d) => d.set(-0.1 * jawPart(p) * scale, 0, 0),
  };
}

function headTargets() {
  const t = { ...jawTargets() };
  const outward = (p, d, w, amount) => d.copy(p).normalize().multiplyScalar(amount * w);
  t.cheekPuff = (p, d) => outward(p, d, near(p, 0.48, -0.3, 0.62, 0.22) + near(p, -0.48, -0.3, 0.62, 0.22), 0.12);
  for (const [side, s] of Object.entries(SIDES)) {
    t[`cheekSquint${side}`] = (p, d) => d.set(0, 0.06 * near(p, 0.42 * s, -0.12, 0.68, 0.16), 0);
    t[`noseSneer${side}`] = (p, d) => d.set(0, 0.05 * near(p, 0.1 * s, -0.08, 0.95, 0.1), 0.01);
    t[`browDown${side}`] = (p, d) => d.set(0, -0.06 * near(p, EYE.x * s, BROW.y, BROW.z, 0.16), 0);
    t[`browOuterUp${side}`] = (p, d) => d.set(0, 0.08 * near(p, 0.48 * s, BROW.y, 0.74, 0.14), 0);
    t[`eyeSquint${side}`] = (p, d) => d.set(0, 0.04 * near(p, EYE.x * s, EYE.y - 0.16, EYE.z, 0.12), 0);
    // The skin at the mouth's corners follows the lips a little.
    t[`mouthSmile${side}`] = (p, d) => { const w = near(p, MOUTH.width * s, MOUTH.y, MOUTH.z, 0.14); d.set(0.03 * s * w, 0.05 * w, 0); };
    t[`mouthFrown${side}`] = (p, d) => d.set(0, -0.05 * near(p, MOUTH.width * s, MOUTH.y, MOUTH.z, 0.14), 0);
  }
  t.browInnerUp = (p, d) => d.set(0, 0.08 * (near(p, 0.12, BROW.y, 0.9, 0.12) + near(p, -0.12, BROW.y, 0.9, 0.12)), 0);
  return t;
}

/**
 * The lips' and the mouth's targets, from a vertex's angle around the mouth (u: 0 at the
 * subject's left corner, π/2 at the top) and its distance from the mouth's centre.
 */
function mouthTargets() {
  const polar = (p) => {
    const x = p.x / MOUTH.width, y = (p.y - MOUTH.y) / MOUTH.height;
    return { u: Math.atan2(y, x), r: Math.hypot(x, y) };
  };
  const lower = (p) => Math.max(0, -Math.sin(polar(p).u)) ** 0.8;
  const upper = (p) => Math.max(0, Math.sin(polar(p).u)) ** 0.8;
  const corner = (p, s) => Math.max(0, s * Math.cos(polar(p).u)) ** 2;
  const towardsCentre = (p, d, amount) => d.set(-p.x * amount, -(p.y - MOUTH.y) * amount, 0);
  const t = {
    // The lower lip rides on the jaw; the opening shows the dark mouth behind the lips.
    jawOpen: (p, d) => d.set(0, -0.2 * lower(p), -0.03 * lower(p)),
    jawForward: (p, d) => d.set(0, 0, 0.08 * lower(p)),
    jawLeft: (p, d) => d.set(0.08 * lower(p), 0, 0),
    jawRight: (p, d) => d.set(-0.08 * lower(p), 0, 0),
    mouthClose: (p, d) => d.set(0, 0.1 * lower(p) - 0.02 * upper(p), 0),
    mouthFunnel: (p, d) => { towardsCentre(p, d, 0.15); d.y += 0.05 * (upper(p) - lower(p)); d.z = 0.06; },
    mouthPucker: (p, d) => { towardsCentre(p, d, 0.4); d.z = 0.09; },
    mouthLeft: (p, d) => d.set(0.08, 0, 0),
    mouthRight: (p, d) => d.set(-0.08, 0, 0),
    mouthRollUpper: (p, d) => d.set(0, -0.03 * upper(p), -0.04 * upper(p)),
    mouthRollLower: (p, d) => d.set(0, 0.03 * lower(p), -0.04 * lower(p)),
    mouthShrugUpper: (p, d) => d.set(0, 0.03 * upper(p), 0.01),
    mouthShrugLower: (p, d) => d.set(0, 0.04 * lower(p), 0.02),
    tongueOut: (p, d) => d.set(0, -0.04 * lower(p), 0),
  };
  for (const [side, s] of Object.entries(SIDES)) {
    t[`mouthSmile${side}`] = (p, d) => { const w = corner(p, s); d.set(0.05 * s * w, 0.07 * w, -0.01 * w); };
    t[`mouthFrown${side}`] = (p, d) => { const w = corner(p, s); d.set(0, -0.07 * w, 0); };
    t[`mouthDimple${side}`] = (p, d) => { const w = corner(p, s); d.set(0.03 * s * w, 0, -0.04 * w); };
    t[`mouthStretch${side}`] = (p, d) => { const w = corner(p, s); d.set(0.07 * s * w, -0.02 * w, 0); };
    t[`mouthPress${side}`] = (p, d) => { const w = corner(p, s) ** 0.5; d.set(0, -0.3 * (p.y - MOUTH.y) * w, 0); };
    t[`mouthUpperUp${side}`] = (p, d) => d.set(0, 0.05 * upper(p) * Math.max(0, 0.5 + 0.5 * s * Math.cos(polar(p).u)), 0);
    t[`mouthLowerDown${side}`] = (p, d) => d.set(0, -0.05 * lower(p) * Math.max(0, 0.5 + 0.5 * s * Math.cos(polar(p).u)), 0);
  }
  return t;
}

function eyeTargets(s, side, pupil) {
  const t = {
    [`eyeBlink${side}`]: (p, d) => d.set(0, -(p.y - EYE.y) * 0.9, 0),
    [`eyeWide${side}`]: (p, d) => d.set(0, (p.y - EYE.y) * 0.3, 0),
    [`eyeSquint${side}`]: (p, d) => d.set(0, -(p.y - EYE.y) * 0.35, 0),
  };
  if (pupil) {
    // The eyes look by moving their pupils; "in" is towards the nose.
    Object.assign(t, {
      [`eyeLookUp${side}`]: (p, d) => d.set(0, 0.05, 0),
      [`eyeLookDown${side}`]: (p, d) => d.set(0, -0.05, 0),
      [`eyeLookIn${side}`]: (p, d) => d.set(-0.05 * s, 0, 0),
      [`eyeLookOut${side}`]: (p, d) => d.set(0.05 * s, 0, 0),
    });
  }
  return t;
}

function browTargets(s, side) {
  const inner = (p) => smoothstep(EYE.x * s + 0.12 * s, EYE.x * s - 0.12 * s, p.x); // 1 at the brow's inner end
  return {
    [`browDown${side}`]: (p, d) => d.set(0, -0.05 - 0.02 * inner(p), 0),
    [`browOuterUp${side}`]: (p, d) => d.set(0, 0.09 * (1 - inner(p)), 0),
    browInnerUp: (p, d) => d.set(0, 0.09 * inner(p), 0),
  };
}

/** The head as a three.js group; `names` are the ARKit names it has targets for (all 52). */
export function createArkitHead() {
  const skin = new THREE.MeshStandardMaterial({ color: 0x6fa8dc, roughness: 0.55, flatShading: true });
  const dark = new THREE.MeshStandardMaterial({ color: 0x2a0f14, roughness: 0.9 });
  const group = new THREE.Group();

  // The head: an icosphere stretched to a head's proportions, with a nose pushed out of it.
  const headGeometry = new THREE.IcosahedronGeometry(1, 5);
  const pos = headGeometry.getAttribute('position');
  const p = new THREE.Vector3();
  for (let i = 0; i < pos.count; i++) {
    p.fromBufferAttribute(pos, i).multiply(new THREE.Vector3(0.82, 1.08, 0.92));
    p.addScaledVector(p.clone().normalize(), 0.16 * near(p, 0, -0.1, 0.92, 0.13));
    pos.setXYZ(i, p.x, p.y, p.z);
  }
  group.add(meshWithTargets(headGeometry, skin, headTargets()));

  // The mouth: a dark inside, lips around it, a tongue.
  const inside = new THREE.CircleGeometry(1, 48).scale(MOUTH.width * 0.95, MOUTH.height * 0.6, 1).translate(0, MOUTH.y, MOUTH.z - 0.005);
  group.add(meshWithTargets(inside, dark, mouthTargets()));
  const lipMaterial = new THREE.MeshStandardMaterial({ color: 0xc4505a, roughness: 0.4 });
  const lips = new THREE.TorusGeometry(1, 0.22, 10, 64).scale(MOUTH.width, MOUTH.height, MOUTH.height).translate(0, MOUTH.y, MOUTH.z);
  group.add(meshWithTargets(lips, lipMaterial, mouthTargets()));
  const tongue = new THREE.SphereGeometry(1, 16, 8).scale(0.1, 0.03, 0.12).translate(0, MOUTH.y - 0.04, MOUTH.z - 0.12);
  group.add(meshWithTargets(tongue, lipMaterial, {
    ...jawTargets(0.8),
    tongueOut: (q, d) => d.set(0, 0, 0.2),
  }));

  // Eyes (white, squashed by blinks), pupils that look around, brows.
  const white = new THREE.MeshStandardMaterial({ color: 0xf4f1ea, roughness: 0.3 });
  const black = new THREE.MeshStandardMaterial({ color: 0x101010, roughness: 0.2 });
  const browMaterial = new THREE.MeshStandardMaterial({ color: 0x1c2a3a, roughness: 0.8 });
  for (const [side, s] of Object.entries(SIDES)) {
    const eye = new THREE.SphereGeometry(EYE.r, 24, 16).scale(1, 0.8, 0.5).translate(EYE.x * s, EYE.y, EYE.z);
    group.add(meshWithTargets(eye, white, eyeTargets(s, side, false)));
    const pupil = new THREE.CircleGeometry(0.05, 24).translate(EYE.x * s, EYE.y, EYE.z + EYE.r * 0.5 + 0.004);
    group.add(meshWithTargets(pupil, black, eyeTargets(s, side, true)));
    const brow = new THREE.BoxGeometry(0.26, 0.04, 0.05, 8, 1, 1).rotateZ(-0.12 * s).translate(EYE.x * s, BROW.y, BROW.z);
    group.add(meshWithTargets(brow, browMaterial, browTargets(s, side)));
  }

  const names = new Set();
  group.traverse((o) => { if (o.morphTargetDictionary) Object.keys(o.morphTargetDictionary).forEach((n) => names.add(n)); });
  return { group, names: [...names] };
}

/**
 * Poses the head: `weights[k]` is the weight of `names[k]` (the library's ARKIT_BLENDSHAPES
 * order). Every mesh with a target of that name gets it.
 */
export function setArkitWeights(group, names, weights) {
  group.traverse((mesh) => {
    const dict = mesh.morphTargetDictionary;
    if (!dict) return;
    for (let k = 0; k < names.length; k++) {
      const index = dict[names[k]];
      if (index !== undefined) mesh.morphTargetInfluences[index] = weights[k];
    }
  });
}
