/**
 * Vertex normals for a deforming mesh, recomputed every frame.
 *
 * glTF heads split vertices along UV seams; three's computeVertexNormals would then shade each
 * side of a seam separately and draw a visible crease. We accumulate area-weighted face normals,
 * then share the sum among vertices that sit at the same rest position.
 */
export class SeamAwareNormals {
  private readonly index: ArrayLike<number>;
  private readonly vertexCount: number;
  /** For every vertex, the representative vertex of its seam group. */
  private readonly groupOf: Uint32Array;
  private readonly accum: Float32Array;

  constructor(restPositions: Float32Array, index: ArrayLike<number>, weldTolerance = 1e-7) {
    this.index = index;
    this.vertexCount = restPositions.length / 3;
    this.accum = new Float32Array(restPositions.length);
    this.groupOf = weldGroups(restPositions, weldTolerance);
  }

  /** Writes unit normals for `positions` into `out` (both xyz-interleaved, vertexCount*3). */
  compute(positions: ArrayLike<number>, out: Float32Array): void {
    const acc = this.accum;
    acc.fill(0);
    const idx = this.index;
    for (let t = 0; t < idx.length; t += 3) {
      const a = idx[t] * 3, b = idx[t + 1] * 3, c = idx[t + 2] * 3;
      const e1x = positions[b] - positions[a], e1y = positions[b + 1] - positions[a + 1], e1z = positions[b + 2] - positions[a + 2];
      const e2x = positions[c] - positions[a], e2y = positions[c + 1] - positions[a + 1], e2z = positions[c + 2] - positions[a + 2];
      // The cross product's length is twice the triangle area: area weighting for free.
      const nx = e1y * e2z - e1z * e2y, ny = e1z * e2x - e1x * e2z, nz = e1x * e2y - e1y * e2x;
      for (const v of [a, b, c]) {
        const g = this.groupOf[v / 3] * 3;
        acc[g] += nx; acc[g + 1] += ny; acc[g + 2] += nz;
      }
    }
    for (let v = 0; v < this.vertexCount; v++) {
      const g = this.groupOf[v] * 3;
      const x = acc[g], y = acc[g + 1], z = acc[g + 2];
      const len = Math.hypot(x, y, z) || 1;
      out[v * 3] = x / len; out[v * 3 + 1] = y / len; out[v * 3 + 2] = z / len;
    }
  }
}

/** Groups vertices whose rest positions coincide (within tolerance) by hashing a grid cell. */
export function weldGroups(positions: Float32Array, tolerance: number): Uint32Array {
  const n = positions.length / 3;
  const groupOf = new Uint32Array(n);
  const cells = new Map<string, number[]>();
  const q = (x: number) => Math.round(x / tolerance);
  for (let v = 0; v < n; v++) {
    const key = `${q(positions[v * 3])},${q(positions[v * 3 + 1])},${q(positions[v * 3 + 2])}`;
    const bucket = cells.get(key);
    if (bucket) { groupOf[v] = bucket[0]; bucket.push(v); }
    else { groupOf[v] = v; cells.set(key, [v]); }
  }
  return groupOf;
}
