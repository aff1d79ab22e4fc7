// The few parts of the Khronos glTF validator (npm gltf-validator, no bundled types) the tests use.
declare module 'gltf-validator' {
  export interface ValidationReport {
    issues: { numErrors: number; numWarnings: number; numInfos: number; messages: { code: string; message: string; pointer?: string; severity: number }[] };
    info?: { animationCount: number; hasMorphTargets: boolean; hasTextures: boolean };
  }
  export function validateBytes(data: Uint8Array, options?: { maxIssues?: number }): Promise<ValidationReport>;
  const validator: { validateBytes: typeof validateBytes };
  export default validator;
}
