import * as THREE from 'three';

/**
 * Moves the lower teeth with the jaw. The model predicts only the head's vertices; a template's
 * teeth are a separate, static mesh, and a mouth that opens over teeth that do not move looks
 * wrong. The lower half of a mesh named like "teeth" is translated each frame by the mean
 * displacement of the head vertices nearest to it (the gums and inner lower lip, which the jaw
 * carries). A template without such a mesh is left alone.
 */
export class JawFollower {
  private readonly anchors: Int32Array;
  private readonly lower: Int32Array;
  private readonly rest: Float32Array;
  private readonly headToTeeth = new THREE.Matrix3();
  private readonly delta = new THREE.Vector3();

  private constructor(private readonly teeth: THREE.Mesh, head: THREE.Mesh, headRest: Float32Array) {
    head.updateWorldMatrix(true, false);
    teeth.updateWorldMatrix(true, false);
    const geometry = teeth.geometry as THREE.BufferGeometry;
    const src = geometry.getAttribute('position');
    this.rest = new Float32Array(src.count * 3);
    for (let i = 0; i < src.count; i++) { this.rest[i * 3] = src.getX(i); this.rest[i * 3 + 1] = src.getY(i); this.rest[i * 3 + 2] = src.getZ(i); }
    const position = new THREE.BufferAttribute(this.rest.slice(), 3);
    position.setUsage(THREE.DynamicDrawUsage);
    geometry.setAttribute('position', position);
    teeth.frustumCulled = false;
    // Work in the head's local space (the model's vertex space).
    const teethToHead = new THREE.Matrix4().copy(head.matrixWorld).invert().multiply(teeth.matrixWorld);
    this.headToTeeth.setFromMatrix4(new THREE.Matrix4().copy(teethToHead).invert());
    const inHead = Array.from({ length: src.count }, (_, i) => new THREE.Vector3(this.rest[i * 3], this.rest[i * 3 + 1], this.rest[i * 3 + 2]).applyMatrix4(teethToHead));
    const ys = inHead.map((v) => v.y);
    const mid = (Math.min(...ys) + Math.max(...ys)) / 2;
    this.lower = Int32Array.from(inHead.map((v, i) => (v.y < mid ? i : -1)).filter((i) => i >= 0));
    const anchors = new Set<number>();
    for (const i of this.lower) anchors.add(nearest(headRest, inHead[i]));
    this.anchors = Int32Array.from(anchors);
  }

  /** Finds the template's teeth mesh; undefined when it has none. */
  static create(scene: THREE.Object3D, head: THREE.Mesh, headRest: Float32Array): JawFollower | undefined {
    let teeth: THREE.Mesh | undefined;
    scene.traverse((o) => {
      const name = `${o.name} ${o.parent?.name ?? ''}`;
      if (!teeth && (o as THREE.Mesh).isMesh && o !== head && /teeth/i.test(name)) teeth = o as THREE.Mesh;
    });
    return teeth ? new JawFollower(teeth, head, headRest) : undefined;
  }

  /** Moves the lower teeth for head vertices `v` (the driven mesh's positions). */
  update(v: ArrayLike<number>, headRest: Float32Array): void {
    let x = 0, y = 0, z = 0;
    for (const a of this.anchors) {
      x += v[a * 3] - headRest[a * 3]; y += v[a * 3 + 1] - headRest[a * 3 + 1]; z += v[a * 3 + 2] - headRest[a * 3 + 2];
    }
    const n = this.anchors.length || 1;
    const d = this.delta.set(x / n, y / n, z / n).applyMatrix3(this.headToTeeth);
    const pos = this.teeth.geometry.getAttribute('position') as THREE.BufferAttribute;
    const arr = pos.array as Float32Array;
    for (const i of this.lower) {
      arr[i * 3] = this.rest[i * 3] + d.x; arr[i * 3 + 1] = this.rest[i * 3 + 1] + d.y; arr[i * 3 + 2] = this.rest[i * 3 + 2] + d.z;
    }
    pos.needsUpdate = true;
  }
}

function nearest(points: Float32Array, p: THREE.Vector3): number {
  let best = 0, bestD = Infinity;
  for (let i = 0; i < points.length / 3; i++) {
    const dx = points[i * 3] - p.x, dy = points[i * 3 + 1] - p.y, dz = points[i * 3 + 2] - p.z;
    const d = dx * dx + dy * dy + dz * dz;
    if (d < bestD) { bestD = d; best = i; }
  }
  return best;
}
