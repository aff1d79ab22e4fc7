/**
 * Page-side helpers for the tests that compare a face's frames across settings (closure
 * guidance, the articulation gain). Installed with `page.addInitScript(installFrameRecorders)`,
 * they put two functions on the page:
 * - `playCollecting(target, samples, rate)` plays the speech on a face or element and resolves to
 *   every frame by index, the end reason and any error events;
 * - `pushInTwoChunks(face, samples, rate, between)` pushes the speech in two chunks; `between` runs
 *   after the first chunk's first three steps have arrived (the worker cannot step past the audio
 *   it has, so the rest of the sentence is still to come). It resolves to the frames by index, the
 *   last frame index received before `between`, the end reason and any error events.
 */
export function installFrameRecorders(): void {
  (window as any).playCollecting = async (target: any, samples: number[], rate: number) => {
    const frames = new Map<number, Float32Array>();
    const onFrame = (e: any) => frames.set(e.detail.index, e.detail.vertices.slice());
    const errors: string[] = [];
    const onError = (e: any) => errors.push(`${e.detail.code}: ${e.detail.message}`);
    target.addEventListener('frame', onFrame);
    target.addEventListener('error', onError);
    const ended = new Promise<any>((ok) => target.addEventListener('end', (e: any) => ok(e.detail), { once: true }));
    await target.playBuffer({ sampleRate: rate, samples: Float32Array.from(samples) });
    const end = await ended;
    target.removeEventListener('frame', onFrame);
    target.removeEventListener('error', onError);
    return { frames, end: end.reason as string, errors };
  };
  (window as any).pushInTwoChunks = async (face: any, samples: number[], rate: number, between: () => void) => {
    const frames = new Map<number, Float32Array>();
    const errors: string[] = [];
    let steps = 0, last = 0;
    let wake = () => {};
    const onFrame = (e: any) => frames.set(e.detail.index, e.detail.vertices.slice());
    const onStep = (e: any) => { steps++; last = Math.max(last, e.detail.first + e.detail.frames - 1); wake(); };
    const onError = (e: any) => errors.push(`${e.detail.code}: ${e.detail.message}`);
    face.addEventListener('frame', onFrame);
    face.addEventListener('step', onStep);
    face.addEventListener('error', onError);
    const all = Float32Array.from(samples), cut = Math.round(all.length * 0.4);
    const ended = new Promise<any>((ok) => face.addEventListener('end', (e: any) => ok(e.detail), { once: true }));
    face.push(all.slice(0, cut), rate);
    await new Promise<void>((ok) => { wake = () => { if (steps >= 3) ok(); }; wake(); });
    const before = last;
    between();
    face.push(all.slice(cut), rate);
    face.end();
    const end = await ended;
    for (const [type, fn] of [['frame', onFrame], ['step', onStep], ['error', onError]] as const) face.removeEventListener(type, fn);
    return { frames, before, end: end.reason as string, errors };
  };
}
