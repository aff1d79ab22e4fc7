import * as THREE from 'three';
import { GLTFExporter } from 'three/examples/jsm/exporters/GLTFExporter.js';
import { FacePolicyError } from '../core/errors';
import { SeamAwareNormals } from '../face/normals';
import type { FaceTemplate } from '../face/template';

/** The template head as the exporter needs it: plain arrays, no renderer state. */
export interface ExportTemplate {
  /** Rest positions of the driven mesh (the model's vertex space, metres). */
  restPositions: Float32Array;
  /** Triangle list. */
  index: ArrayLike<number>;
  uv?: Float32Array;
  /** Morph targets (relative deltas) by name; the ARKit ones become the ARKit head's targets. */
  targets: Map<string, Float32Array>;
  /** Surface look: the base colour and texture of the template's material. */
  color?: THREE.Color;
  /** A GPU-compressed (KTX2) texture is written only when `textureUtils` can decompress it. */
  map?: THREE.Texture;
}

export interface GltfExportInput {
  template: ExportTemplate;
  /** Vertex frames, frame k shown at k / fps; frame 0 is normally the rest pose. */
  frames: readonly Float32Array[];
  fps: number;
  /** ARKit weights per frame (in `names` order); without them the ARKit head is left out. */
  weights?: readonly Float32Array[];
  names?: readonly string[];
  /** Include the per-vertex animation (one morph target per frame). Default true. */
  vertexAnimation?: boolean;
  /**
   * three's WebGLTextureUtils (examples/jsm/utils), in a browser: decompresses a KTX2 texture so
   * it can be written as PNG. Without it a compressed texture is left out (geometry is what counts).
   */
  textureUtils?: { decompress(texture: THREE.Texture, maxTextureSize?: number): Promise<THREE.Texture> | THREE.Texture };
}

/**
 * The vertex animation stores one morph target per frame (8082 floats, 32 KB each): 30 s is
 * 900 targets, 29 MB. Longer animations are refused rather than written as files that importers
 * choke on; the frames file and the ARKit animation have no such limit.
 */
export const MAX_VERTEX_ANIMATION_FRAMES = 900;

export const GLTF_NODE_ARKIT = 'arkit_head';
export const GLTF_NODE_VERTICES = 'vertex_animation';
export const GLTF_CLIP_ARKIT = 'arkit_weights';
export const GLTF_CLIP_VERTICES = 'vertex_animation';

/**
 * The export view of a loaded template. The renderer's own geometry is not used: its positions are
 * the frame on screen. Its texture is passed on as it is (KTX2 needs `textureUtils` to be written).
 */
export function exportTemplateOf(face: FaceTemplate): ExportTemplate {
  const geometry = face.driven.geometry;
  const uv = geometry.getAttribute('uv');
  const material = (Array.isArray(face.driven.material) ? face.driven.material[0] : face.driven.material) as THREE.MeshStandardMaterial;
  const uvs = uv ? Float32Array.from({ length: uv.count * 2 }, (_, i) => (i % 2 ? uv.getY(i >> 1) : uv.getX(i >> 1))) : undefined;
  return {
    restPositions: face.restPositions,
    index: geometry.index!.array,
    uv: uvs,
    targets: face.targets,
    color: material?.color?.clone(),
    map: material?.map ?? undefined,
  };
}

/**
 * A binary glTF (.glb) of one animation, written by three.js's GLTFExporter:
 *  - node `arkit_head`: the template with its 52 ARKit morph targets, animated by the clip
 *    `arkit_weights` (LINEAR, one key per frame) — retarget it to any head with ARKit names;
 *  - node `vertex_animation`: the template with one morph target per frame (`frame_00000`, ...),
 *    animated by the clip `vertex_animation` (STEP, one-hot): exactly the model's vertices.
 * Layout and limits are documented in docs/export.md.
 */
export async function exportAnimationGltf(input: GltfExportInput): Promise<ArrayBuffer> {
  const { template, frames, fps, weights, names } = input;
  const withVertices = input.vertexAnimation ?? true;
  const n = template.restPositions.length;
  if (!(fps > 0)) throw new FacePolicyError('export-failed', `Cannot export an animation at ${fps} frames per second.`);
  if (frames.length === 0) throw new FacePolicyError('export-failed', 'There is no animation to export yet: play a file or use the microphone first.');
  frames.forEach((f, k) => {
    if (f.length !== n) throw new FacePolicyError('export-failed', `Frame ${k} has ${f.length / 3} vertices, the template ${n / 3}.`);
  });
  if (withVertices && frames.length > MAX_VERTEX_ANIMATION_FRAMES) {
    throw new FacePolicyError('export-failed',
      `The animation has ${frames.length} frames (${(frames.length / fps).toFixed(1)} s); the glTF vertex animation holds at most ` +
      `${MAX_VERTEX_ANIMATION_FRAMES} (${(MAX_VERTEX_ANIMATION_FRAMES / fps).toFixed(0)} s, one morph target per frame). ` +
      'Export the ARKit animation alone (vertexAnimation: false) or the frames file, which have no length limit.');
  }
  if (weights && (!names || weights.length !== frames.length || weights.some((w) => w.length !== names.length))) {
    throw new FacePolicyError('export-failed',
      `ARKit weights must come with their names and one vector per frame (got ${weights.length} vectors for ${frames.length} frames).`);
  }
  if (!weights && !withVertices) throw new FacePolicyError('export-failed', 'Nothing to export: neither ARKit weights nor the vertex animation was asked for.');

  const times = Float32Array.from(frames, (_, k) => k / fps);
  const compressed = (template.map as THREE.CompressedTexture | undefined)?.isCompressedTexture;
  const map = template.map && (!compressed || input.textureUtils) ? template.map : null;
  const material = new THREE.MeshStandardMaterial({ color: map ? template.color ?? 0xffffff : 0xd8b4a0, roughness: 0.9, metalness: 0, map });
  const scene = new THREE.Scene();
  const clips: THREE.AnimationClip[] = [];

  if (weights && names) {
    const targets = names.map((name) => template.targets.get(name) ?? new Float32Array(n));
    const mesh = morphMesh(template, GLTF_NODE_ARKIT, material, names, targets);
    scene.add(mesh);
    const values = new Float32Array(frames.length * names.length);
    weights.forEach((w, k) => values.set(w, k * names.length));
    const track = new THREE.NumberKeyframeTrack(`${GLTF_NODE_ARKIT}.morphTargetInfluences`, times, values, THREE.InterpolateLinear);
    clips.push(new THREE.AnimationClip(GLTF_CLIP_ARKIT, -1, [track]));
  }

  if (withVertices) {
    const rest = template.restPositions;
    const deltas = frames.map((f) => Float32Array.from(f, (v, i) => v - rest[i]));
    const frameNames = frames.map((_, k) => `frame_${String(k).padStart(5, '0')}`);
    const mesh = morphMesh(template, GLTF_NODE_VERTICES, material, frameNames, deltas);
    // Beside the ARKit head, not inside it, so both can be seen at once after import.
    if (weights) mesh.position.x = headWidth(rest) * 1.3;
    scene.add(mesh);
    const values = new Float32Array(frames.length * frames.length);
    for (let k = 0; k < frames.length; k++) values[k * frames.length + k] = 1;
    const track = new THREE.NumberKeyframeTrack(`${GLTF_NODE_VERTICES}.morphTargetInfluences`, times, values, THREE.InterpolateDiscrete);
    clips.push(new THREE.AnimationClip(GLTF_CLIP_VERTICES, -1, [track]));
  }

  const exporter = new GLTFExporter();
  if (input.textureUtils) exporter.setTextureUtils(input.textureUtils as Parameters<GLTFExporter['setTextureUtils']>[0]);
  try {
    const glb = await exporter.parseAsync(scene, { binary: true, animations: clips, onlyVisible: false });
    if (!(glb instanceof ArrayBuffer)) throw new Error('the exporter did not return binary glTF');
    return glb;
  } catch (e) {
    throw new FacePolicyError('export-failed', `The glTF could not be written: ${(e as Error).message}`);
  } finally {
    scene.traverse((o) => { if ((o as THREE.Mesh).isMesh) (o as THREE.Mesh).geometry.dispose(); });
    material.dispose();
  }
}

/**
 * One mesh of the template with the given relative morph targets. Every mesh gets its own
 * attribute objects: the exporter caches accessors by attribute, and shared ones get mixed up.
 */
function morphMesh(template: ExportTemplate, name: string, material: THREE.Material, targetNames: readonly string[], targets: readonly Float32Array[]): THREE.Mesh {
  const rest = template.restPositions;
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute('position', new THREE.BufferAttribute(rest.slice(), 3));
  const normals = new Float32Array(rest.length);
  new SeamAwareNormals(rest, template.index).compute(rest, normals);
  geometry.setAttribute('normal', new THREE.BufferAttribute(normals, 3));
  if (template.uv) geometry.setAttribute('uv', new THREE.BufferAttribute(template.uv.slice(), 2));
  geometry.setIndex(Array.from(template.index));
  geometry.morphTargetsRelative = true;
  geometry.morphAttributes.position = targets.map((d) => new THREE.BufferAttribute(d, 3));
  const mesh = new THREE.Mesh(geometry, material);
  mesh.name = name;
  mesh.morphTargetInfluences = targets.map(() => 0);
  mesh.morphTargetDictionary = Object.fromEntries(targetNames.map((t, k) => [t, k]));
  return mesh;
}

function headWidth(rest: Float32Array): number {
  let lo = Infinity, hi = -Infinity;
  for (let i = 0; i < rest.length; i += 3) { lo = Math.min(lo, rest[i]); hi = Math.max(hi, rest[i]); }
  return hi - lo;
}
