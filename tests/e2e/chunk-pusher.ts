/**
 * A page-side helper for the tests that switch a setting mid-utterance (closure guidance, the
 * articulation gain): installed with `page.addInitScript(installChunkPusher)`, it puts
 * `window.pushInTwoChunks(face, samples, rate, between)` on the page. That pushes the speech in
 * two chunks; `between` runs after the first chunk's first three steps have arrived (the worker
 * cannot step past the audio it has, so the rest of the sentence is still to come). It resolves
 * to the frames by index, the last frame index received before `between`, the end reason and any
 * error events.
 */
export function installChunkPusher(): void {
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
