import { FacePolicyError } from '../core/errors';
import { modelPathProblem } from '../core/model-paths';

/**
 * A model folder's template may only use resources inside the folder: every `uri` of its
 * buffers and images must be embedded (`data:`) or a plain relative path (the same rule as the
 * manifest's paths), so a template cannot make the page fetch from another origin or outside
 * the folder. Reads the JSON of a .glb or a .gltf; throws `template-invalid` naming the URI.
 */
export function checkGltfUris(data: ArrayBuffer, url: string): void {
  const json = gltfJson(data);
  if (!json) return; // not parseable here: the glTF loader says what is wrong with it
  for (const kind of ['buffers', 'images'] as const) {
    const list = (json as Record<string, unknown>)[kind];
    if (!Array.isArray(list)) continue;
    list.forEach((item, i) => {
      const uri = (item as { uri?: unknown } | null)?.uri;
      if (uri === undefined || (typeof uri === 'string' && uri.startsWith('data:'))) return;
      const problem = modelPathProblem(uri);
      if (problem) {
        throw new FacePolicyError('template-invalid',
          `The template ${url} refers to ${kind}[${i}].uri ${JSON.stringify(uri)}, which ${problem}. A template's buffers and images must be ` +
          'embedded or lie inside the model folder; re-export the template (facepolicy template) as a self-contained .glb.');
      }
    });
  }
}

function gltfJson(data: ArrayBuffer): unknown {
  const bytes = new Uint8Array(data);
  try {
    if (bytes.length >= 20 && String.fromCharCode(...bytes.subarray(0, 4)) === 'glTF') {
      const view = new DataView(data);
      const length = view.getUint32(12, true);
      if (view.getUint32(16, true) !== 0x4e4f534a || 20 + length > bytes.length) return undefined; // 'JSON'
      return JSON.parse(new TextDecoder().decode(bytes.subarray(20, 20 + length)));
    }
    return JSON.parse(new TextDecoder().decode(bytes));
  } catch {
    return undefined;
  }
}
