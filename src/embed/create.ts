import type { FaceOptions } from '../player/events';
import { checkGain, FacePlayer } from '../player/face-player';

/**
 * A face in `target`: a canvas of your own, or any element, which gets a canvas filling it.
 * Loading starts at once when `options.model` is set; `await face.loaded()` waits for it, and
 * failures are fired as `error` events too. `dispose()` removes a canvas made here.
 */
export function createFace(target: HTMLElement, options: FaceOptions = {}): FacePlayer {
  if (options.articulationGain !== undefined) checkGain(options.articulationGain); // before a canvas is added
  let canvas: HTMLCanvasElement;
  let made = false;
  if (target instanceof HTMLCanvasElement) {
    canvas = target;
  } else {
    canvas = document.createElement('canvas');
    canvas.style.display = 'block';
    canvas.style.width = '100%';
    canvas.style.height = '100%';
    target.append(canvas);
    made = true;
  }
  const face = new FacePlayer(canvas, options);
  if (made) {
    const dispose = face.dispose.bind(face);
    face.dispose = () => { dispose(); canvas.remove(); };
  }
  if (options.model) face.load().catch(() => {}); // fired as `error`; loaded() rejects with it
  return face;
}
