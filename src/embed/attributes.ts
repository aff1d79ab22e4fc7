/**
 * `<face-policy>`'s attributes and the properties that reflect them (DOM-free, so it can be
 * unit-tested with a fake element). Every attribute is a property of the same name in camelCase;
 * reading the property reads the attribute, setting it sets the attribute (null or undefined
 * removes it), as with the built-in elements and model-viewer.
 */
import type { BackendPreference } from '../core/protocol';

/** What an attribute holds, and so the property's type. */
type Kind = 'string' | 'boolean' | 'number' | 'backend' | 'textures' | 'on-off';

/** Attribute name → [property name, kind]. `steps` is the old name of `ddim-steps` (kept as an alias). */
export const ELEMENT_ATTRIBUTES = {
  model: ['model', 'string'],
  src: ['src', 'string'],
  autoplay: ['autoplay', 'boolean'],
  'allow-cross-origin': ['allowCrossOrigin', 'boolean'],
  assets: ['assets', 'string'],
  'ddim-steps': ['ddimSteps', 'number'],
  steps: ['steps', 'number'],
  backend: ['backend', 'backend'],
  threads: ['threads', 'number'],
  background: ['background', 'string'],
  textures: ['textures', 'textures'],
  arkit: ['arkit', 'boolean'],
  'closure-guidance': ['closureGuidance', 'on-off'],
  'articulation-gain': ['articulationGain', 'number'],
  'camera-yaw': ['cameraYaw', 'number'],
  'camera-pitch': ['cameraPitch', 'number'],
  'camera-fov': ['cameraFov', 'number'],
  'camera-distance': ['cameraDistance', 'number'],
} as const satisfies Record<string, readonly [string, Kind]>;

export type FacePolicyAttributeName = keyof typeof ELEMENT_ATTRIBUTES;

/**
 * The element's reflected properties and their types (what a framework binds). A number or
 * string property is null while its attribute is absent (the default applies).
 */
export interface FacePolicyProperties {
  /** URL of a model folder (`model`); setting it loads the model. */
  model: string | null;
  /** Audio URL for `playUrl()` and `autoplay` (`src`). */
  src: string | null;
  autoplay: boolean;
  /** Allow a model folder on another origin (`allow-cross-origin`); read at each load, so a change applies to the next one. */
  allowCrossOrigin: boolean;
  /** Base URL of `ort/` and `basis/` (`assets`); read when the element connects. */
  assets: string | null;
  /** DDIM steps per policy step (`ddim-steps`, or its old name `steps`); null: the model's default. */
  ddimSteps: number | null;
  /** @deprecated The old name of `ddimSteps` (attribute `steps`); `ddim-steps` wins when both are set. */
  steps: number | null;
  /** `auto` (also when absent or invalid), `wasm` or `webgpu`; read when the element connects. */
  backend: BackendPreference;
  /** WASM threads; read when the element connects. */
  threads: number | null;
  background: string | null;
  /** `all` (also when absent or invalid) or `plain`; read when the element connects. */
  textures: 'all' | 'plain';
  arkit: boolean;
  /**
   * Closure guidance of a model that has it (`closure-guidance`: "on", or absent; "off" switches
   * it off, any other value counts as on); applies at once to what plays. Setting writes "on" or
   * "off"; null removes the attribute (on).
   */
  closureGuidance: boolean;
  /**
   * Articulation gain of a model that has one (`articulation-gain`; contract section 6b): a finite
   * number with 0 < G <= 4, 1 shows the loop's frames unchanged; null (absent, or not a number)
   * is the model's own. Applies at once to what plays; a value out of range fires `error`.
   */
  articulationGain: number | null;
  cameraYaw: number | null;
  cameraPitch: number | null;
  cameraFov: number | null;
  cameraDistance: number | null;
}

/** The attributes as a framework writes them in markup (JSX, Vue templates): strings, numbers, booleans. */
export type FacePolicyAttributes = {
  [A in FacePolicyAttributeName]?: A extends 'autoplay' | 'allow-cross-origin' | 'arkit' ? boolean | '' : A extends 'backend' ? BackendPreference : A extends 'textures' ? 'all' | 'plain' : A extends 'closure-guidance' ? 'on' | 'off' : string | number;
};

/** The few DOM methods reflection needs. */
export interface AttributeHost {
  getAttribute(name: string): string | null;
  setAttribute(name: string, value: string): void;
  removeAttribute(name: string): void;
  hasAttribute(name: string): boolean;
}

const BACKENDS: readonly string[] = ['auto', 'wasm', 'webgpu'];

/** The property's value from the attribute. */
export function readAttribute(host: AttributeHost, attr: FacePolicyAttributeName): unknown {
  const kind: Kind = ELEMENT_ATTRIBUTES[attr][1];
  if (attr === 'ddim-steps' && !host.hasAttribute('ddim-steps')) attr = 'steps'; // the alias
  const raw = host.getAttribute(attr);
  switch (kind) {
    case 'boolean': return raw !== null;
    case 'string': return raw;
    case 'number': {
      if (raw === null || raw.trim() === '') return null;
      const n = Number(raw);
      return Number.isFinite(n) ? n : null;
    }
    case 'backend': return raw !== null && BACKENDS.includes(raw) ? raw : 'auto';
    case 'textures': return raw === 'plain' ? 'plain' : 'all';
    case 'on-off': return raw?.trim().toLowerCase() !== 'off';
  }
}

/** Sets (or, for null, undefined and false, removes) the attribute behind a property. */
export function writeAttribute(host: AttributeHost, attr: FacePolicyAttributeName, value: unknown): void {
  const kind: Kind = ELEMENT_ATTRIBUTES[attr][1];
  if (attr === 'ddim-steps' && (value === null || value === undefined)) host.removeAttribute('steps'); // back to the default
  if (value === null || value === undefined || (kind === 'boolean' && !value)) host.removeAttribute(attr);
  else if (kind === 'on-off') host.setAttribute(attr, value ? 'on' : 'off');
  else host.setAttribute(attr, kind === 'boolean' ? '' : String(value));
}

/** Defines the reflected properties on a class's prototype (the element's). */
export function defineReflectedProperties(proto: object): void {
  for (const [attr, [prop]] of Object.entries(ELEMENT_ATTRIBUTES)) {
    Object.defineProperty(proto, prop, {
      configurable: true,
      enumerable: true,
      get(this: AttributeHost) { return readAttribute(this, attr as FacePolicyAttributeName); },
      set(this: AttributeHost, v: unknown) { writeAttribute(this, attr as FacePolicyAttributeName, v); },
    });
  }
}

/**
 * A property set on the element before it was defined (a framework may set them on the plain
 * element) is an own property hiding the reflected one: set it again through the accessor.
 */
export function upgradeProperties(el: object): void {
  for (const [prop] of Object.values(ELEMENT_ATTRIBUTES)) {
    if (!Object.prototype.hasOwnProperty.call(el, prop)) continue;
    const value = (el as Record<string, unknown>)[prop];
    delete (el as Record<string, unknown>)[prop];
    (el as Record<string, unknown>)[prop] = value;
  }
}
