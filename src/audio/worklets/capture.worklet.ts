/**
 * AudioWorklet processor that forwards the microphone's samples to the main thread. Render
 * quanta are 128 frames; posting each would mean ~125 messages a second, so they are batched.
 */
declare class AudioWorkletProcessor {
  readonly port: MessagePort;
}
declare function registerProcessor(name: string, ctor: new (options?: unknown) => AudioWorkletProcessor): void;
declare const sampleRate: number;

class CaptureProcessor extends AudioWorkletProcessor {
  private readonly size: number;
  private batch: Float32Array;
  private filled = 0;
  private stopped = false;

  constructor() {
    super();
    // ~20 ms batches: small against a policy step, few enough messages.
    this.size = Math.max(128, Math.round((sampleRate * 0.02) / 128) * 128);
    this.batch = new Float32Array(this.size);
    this.port.onmessage = (e) => { if (e.data === 'stop') this.stopped = true; };
  }

  process(inputs: Float32Array[][]): boolean {
    if (this.stopped) return false;
    const channels = inputs[0];
    if (!channels || channels.length === 0) return true;
    const n = channels[0].length;
    for (let i = 0; i < n; i++) {
      let s = 0;
      for (const ch of channels) s += ch[i];
      this.batch[this.filled++] = s / channels.length;
      if (this.filled === this.size) {
        // Transferring detaches the batch, so the next one is a fresh array of the stored size.
        this.port.postMessage(this.batch, [this.batch.buffer]);
        this.batch = new Float32Array(this.size);
        this.filled = 0;
      }
    }
    return true;
  }
}

registerProcessor('facepolicy-capture', CaptureProcessor);
