import { describe, expect, it } from 'vitest';
import { defineReflectedProperties, ELEMENT_ATTRIBUTES, type AttributeHost, type FacePolicyProperties } from '../../src/embed/attributes';
import { ProgressFraction } from '../../src/embed/progress';

/** The attribute half of an element: enough for the reflected properties. */
class FakeElement implements AttributeHost {
  readonly attrs = new Map<string, string>();
  getAttribute(name: string): string | null { return this.attrs.get(name) ?? null; }
  setAttribute(name: string, value: string): void { this.attrs.set(name, String(value)); }
  removeAttribute(name: string): void { this.attrs.delete(name); }
  hasAttribute(name: string): boolean { return this.attrs.has(name); }
}
interface FakeElement extends FacePolicyProperties {}
defineReflectedProperties(FakeElement.prototype);

describe('<face-policy> attributes as properties', () => {
  it('has a camelCase property for every attribute', () => {
    const camel = (a: string) => a.replace(/-([a-z])/g, (_, c: string) => c.toUpperCase());
    for (const [attr, [prop]] of Object.entries(ELEMENT_ATTRIBUTES)) {
      expect(prop).toBe(camel(attr));
      expect(Object.getOwnPropertyDescriptor(FakeElement.prototype, prop)?.set).toBeTypeOf('function');
    }
    expect(Object.keys(ELEMENT_ATTRIBUTES).sort()).toEqual([
      'allow-cross-origin', 'arkit', 'articulation-gain', 'assets', 'autoplay', 'backend', 'background', 'camera-distance', 'camera-fov',
      'camera-pitch', 'camera-yaw', 'closure-guidance', 'ddim-steps', 'model', 'src', 'steps', 'textures', 'threads',
    ]);
  });

  it('strings: set sets the attribute, null removes it', () => {
    const el = new FakeElement();
    expect(el.model).toBeNull();
    el.model = '/models/default/';
    expect(el.getAttribute('model')).toBe('/models/default/');
    el.setAttribute('src', 'a.wav');
    expect(el.src).toBe('a.wav');
    el.model = null;
    expect(el.hasAttribute('model')).toBe(false);
    el.assets = 'https://cdn.example/fp/';
    el.background = '#202020';
    expect([el.getAttribute('assets'), el.getAttribute('background')]).toEqual(['https://cdn.example/fp/', '#202020']);
  });

  it('booleans: true sets an empty attribute, false removes it', () => {
    const el = new FakeElement();
    for (const [prop, attr] of [['autoplay', 'autoplay'], ['arkit', 'arkit'], ['allowCrossOrigin', 'allow-cross-origin']] as const) {
      expect(el[prop]).toBe(false);
      el[prop] = true;
      expect(el.getAttribute(attr)).toBe('');
      expect(el[prop]).toBe(true);
      el[prop] = false;
      expect(el.hasAttribute(attr)).toBe(false);
    }
    el.setAttribute('arkit', 'false'); // as in HTML: present is on
    expect(el.arkit).toBe(true);
  });

  it('numbers: parsed from the attribute, null when absent or not a number', () => {
    const el = new FakeElement();
    expect(el.cameraYaw).toBeNull();
    el.cameraYaw = 12.5;
    expect(el.getAttribute('camera-yaw')).toBe('12.5');
    expect(el.cameraYaw).toBe(12.5);
    el.setAttribute('camera-fov', '40');
    expect(el.cameraFov).toBe(40);
    el.setAttribute('threads', 'many');
    expect(el.threads).toBeNull();
    el.setAttribute('camera-distance', '');
    expect(el.cameraDistance).toBeNull();
    el.cameraPitch = 3;
    el.cameraPitch = null;
    expect(el.hasAttribute('camera-pitch')).toBe(false);
  });

  it('articulationGain is articulation-gain: a number, null (the model\'s gain) when absent or not a number', () => {
    const el = new FakeElement();
    expect(el.articulationGain).toBeNull();
    el.articulationGain = 1;
    expect(el.getAttribute('articulation-gain')).toBe('1');
    el.setAttribute('articulation-gain', '1.75');
    expect(el.articulationGain).toBe(1.75);
    el.setAttribute('articulation-gain', 'strong');
    expect(el.articulationGain).toBeNull();
    el.articulationGain = null;
    expect(el.hasAttribute('articulation-gain')).toBe(false);
  });

  it('enumerations: backend and textures fall back to their defaults', () => {
    const el = new FakeElement();
    expect([el.backend, el.textures]).toEqual(['auto', 'all']);
    el.backend = 'wasm';
    el.textures = 'plain';
    expect([el.getAttribute('backend'), el.getAttribute('textures')]).toEqual(['wasm', 'plain']);
    el.setAttribute('backend', 'gpu');
    el.setAttribute('textures', 'none');
    expect([el.backend, el.textures]).toEqual(['auto', 'all']);
  });

  it('closureGuidance is closure-guidance: on when absent, off only for "off"', () => {
    const el = new FakeElement();
    expect(el.closureGuidance).toBe(true); // absent: the model's guidance applies
    el.closureGuidance = false;
    expect(el.getAttribute('closure-guidance')).toBe('off');
    expect(el.closureGuidance).toBe(false);
    el.closureGuidance = true;
    expect(el.getAttribute('closure-guidance')).toBe('on');
    expect(el.closureGuidance).toBe(true);
    for (const [raw, on] of [['off', false], [' OFF ', false], ['Off', false], ['on', true], ['', true], ['false', true], ['0', true]] as const) {
      el.setAttribute('closure-guidance', raw);
      expect(el.closureGuidance, `closure-guidance="${raw}"`).toBe(on);
    }
    el.closureGuidance = false;
    el.closureGuidance = null as unknown as boolean; // as a framework clears a binding
    expect(el.hasAttribute('closure-guidance')).toBe(false);
    expect(el.closureGuidance).toBe(true);
  });

  it('ddimSteps is ddim-steps, with steps as its old name', () => {
    const el = new FakeElement();
    expect(el.ddimSteps).toBeNull();
    el.setAttribute('steps', '4');
    expect(el.ddimSteps).toBe(4); // the alias
    expect(el.steps).toBe(4);
    el.ddimSteps = 2;
    expect(el.getAttribute('ddim-steps')).toBe('2');
    expect(el.ddimSteps).toBe(2); // ddim-steps wins over steps
    el.ddimSteps = null; // back to the model's default: both names gone
    expect(el.hasAttribute('ddim-steps') || el.hasAttribute('steps')).toBe(false);
    el.steps = 1;
    expect([el.getAttribute('steps'), el.ddimSteps]).toEqual(['1', 1]);
  });
});

describe('progress fraction', () => {
  it('is monotone in [0, 1] while the total grows, and ends at exactly 1 at ready', () => {
    const p = new ProgressFraction();
    const fractions: number[] = [];
    // The first response's size arrives before the others': the total grows under the fraction.
    const events = [
      { loaded: 0, total: 0, file: 'a' }, { loaded: 5, total: 10, file: 'a' }, { loaded: 10, total: 10, file: 'a' },
      { loaded: 12, total: 110, file: 'b' }, { loaded: 60, total: 110, file: 'b' }, { loaded: 110, total: 110, file: 'b' },
      { loaded: 120, total: 100, file: 'c' }, // a body longer than announced
    ];
    for (const e of events) {
      const d = p.bytes(e);
      expect(d).toMatchObject(e); // the byte counts stay in the detail
      fractions.push(d.fraction);
    }
    const last = p.ready();
    fractions.push(last.fraction);
    for (let i = 1; i < fractions.length; i++) expect(fractions[i]).toBeGreaterThanOrEqual(fractions[i - 1]);
    expect(Math.min(...fractions)).toBeGreaterThanOrEqual(0);
    expect(fractions.slice(0, -1).every((f) => f < 1)).toBe(true);
    expect(last).toEqual({ loaded: 120, total: 120, file: 'c', fraction: 1 });
    expect(p.bytes({ loaded: 1, total: 100, file: 'a' }).fraction).toBeLessThan(0.05); // the next load starts again
  });

  it('reaches 1 at ready also when nothing was downloaded (a model already loaded by another face)', () => {
    expect(new ProgressFraction().ready().fraction).toBe(1);
  });
});

describe('properties set before the element was defined', () => {
  it('go through to the attributes when it upgrades', async () => {
    const { upgradeProperties } = await import('../../src/embed/attributes');
    class Plain extends FakeElement {}
    const el = new Plain();
    Object.defineProperty(el, 'ddimSteps', { value: 4, writable: true, configurable: true, enumerable: true }); // as on an undefined element
    Object.defineProperty(el, 'arkit', { value: true, writable: true, configurable: true, enumerable: true });
    Object.defineProperty(el, 'closureGuidance', { value: false, writable: true, configurable: true, enumerable: true });
    expect(el.hasAttribute('ddim-steps')).toBe(false);
    upgradeProperties(el);
    expect([el.getAttribute('ddim-steps'), el.getAttribute('arkit'), el.getAttribute('closure-guidance')]).toEqual(['4', '', 'off']);
    expect(el.closureGuidance).toBe(false);
    expect(Object.prototype.hasOwnProperty.call(el, 'ddimSteps')).toBe(false);
    expect(el.ddimSteps).toBe(4);
  });
});
