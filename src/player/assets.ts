/**
 * The library's runtime files (ort/ with onnxruntime-web's .mjs/.wasm, basis/ with the KTX2
 * transcoder) are shipped next to its module; this is where they are looked for by default.
 * The library build keeps every main-thread chunk in its root folder, so any chunk's URL works.
 */
export function defaultAssetsBase(): string {
  return new URL(/* @vite-ignore */ './', import.meta.url).href;
}
