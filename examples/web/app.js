// PhasorNet in the browser: the standard-ops export (phasor-export --ops standard) in
// onnxruntime-web, WebGPU where the browser has it, else WebAssembly (SIMD, threads where the
// page is cross-origin isolated, as serve.py makes it).
import * as ort from "./node_modules/onnxruntime-web/dist/ort.webgpu.min.mjs";

ort.env.wasm.wasmPaths = new URL("./node_modules/onnxruntime-web/dist/", import.meta.url).href;
ort.env.wasm.numThreads = self.crossOriginIsolated ? navigator.hardwareConcurrency : 1;

const status = document.getElementById("status");
const say = (text) => { status.textContent = text; };

async function open(model) {
  const providers = navigator.gpu && (await navigator.gpu.requestAdapter().catch(() => null))
    ? ["webgpu", "wasm"] : ["wasm"];
  const session = await ort.InferenceSession.create(model, { executionProviders: providers });
  return { session, provider: providers[0] };
}

// RGBA bytes of a W x H image as the model's input: float32 [1, 3, H, W], RGB in 0..255.
function planes(rgba, width, height) {
  const n = width * height;
  const out = new Float32Array(3 * n);
  for (let i = 0; i < n; i++) {
    out[i] = rgba[4 * i];
    out[n + i] = rgba[4 * i + 1];
    out[2 * n + i] = rgba[4 * i + 2];
  }
  return new ort.Tensor("float32", out, [1, 3, height, width]);
}

// The turbo colour map (the same polynomial as phasor infer --color), t in 0..1.
function turbo(t) {
  const c = [
    [0.13572138, 4.6153926, -42.66032258, 132.13108234, -152.94239396, 59.28637943],
    [0.09140261, 2.19418839, 4.84296658, -14.18503333, 4.27729857, 2.82956604],
    [0.1066733, 12.64194608, -60.58204836, 110.36276771, -89.90310912, 27.34824973],
  ];
  return c.map((k) => {
    const v = k[0] + t * (k[1] + t * (k[2] + t * (k[3] + t * (k[4] + t * k[5]))));
    return Math.round(255 * Math.min(1, Math.max(0, v)));
  });
}

function draw(disparity, width, height) {
  let lo = Infinity, hi = -Infinity;
  for (const v of disparity) { if (Number.isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); } }
  const canvas = document.getElementById("view");
  canvas.width = width;
  canvas.height = height;
  const ctx = canvas.getContext("2d");
  const img = ctx.createImageData(width, height);
  const span = hi > lo ? hi - lo : 1;
  for (let i = 0; i < width * height; i++) {
    const [r, g, b] = turbo((disparity[i] - lo) / span);
    img.data.set([r, g, b, 255], 4 * i);
  }
  ctx.putImageData(img, 0, 0);
  return [lo, hi];
}

let model = null;

// Runs the pair and draws it; returns the disparity and the milliseconds the model took. The
// browser test calls this through window.phasor.
async function run(left, right, width, height) {
  if (width < 64 || height < 64) throw new Error(`the pair is ${width}x${height}; the model needs at least 64x64`);
  const feeds = { left: planes(left, width, height), right: planes(right, width, height) };
  const started = performance.now();
  const out = await model.session.run(feeds);
  const ms = performance.now() - started;
  const disparity = out.disparity.data;
  const [lo, hi] = draw(disparity, width, height);
  const input = document.getElementById("input");
  input.width = width;
  input.height = height;
  input.getContext("2d").putImageData(new ImageData(new Uint8ClampedArray(left), width, height), 0, 0);
  say(`${width}x${height} in ${ms.toFixed(0)} ms (${model.provider}); disparity ${lo.toFixed(2)} to ${hi.toFixed(2)} px`);
  return { disparity: Array.from(disparity), ms, provider: model.provider };
}

// The image's own bytes: no colour management, no premultiplied alpha, as a decoder outside a
// browser reads them.
async function pixels(source) {
  const bitmap = await createImageBitmap(source, { colorSpaceConversion: "none", premultiplyAlpha: "none" });
  const canvas = new OffscreenCanvas(bitmap.width, bitmap.height);
  const ctx = canvas.getContext("2d");
  ctx.drawImage(bitmap, 0, 0);
  return { rgba: ctx.getImageData(0, 0, bitmap.width, bitmap.height).data, width: bitmap.width, height: bitmap.height };
}

// A pair from two image URLs, as the test gives it.
async function runUrls(leftUrl, rightUrl) {
  const [l, r] = await Promise.all([leftUrl, rightUrl].map(async (u) => pixels(await (await fetch(u)).blob())));
  if (l.width !== r.width || l.height !== r.height) throw new Error("the two images differ in size");
  return run(l.rgba, r.rgba, l.width, l.height);
}

const inputs = ["left", "right"].map((id) => document.getElementById(id));
const button = document.getElementById("run");
inputs.forEach((i) => i.addEventListener("change", () => { button.disabled = !inputs.every((x) => x.files.length); }));
button.addEventListener("click", async () => {
  try {
    button.disabled = true;
    say("running…");
    const [l, r] = await Promise.all(inputs.map((i) => pixels(i.files[0])));
    if (l.width !== r.width || l.height !== r.height) throw new Error("the two images differ in size");
    await run(l.rgba, r.rgba, l.width, l.height);
  } catch (e) {
    say(`error: ${e.message}`);
  } finally {
    button.disabled = false;
  }
});

window.phasor = { ready: (async () => {
  try {
    model = await open("model.onnx");
    say(`model loaded (${model.provider}); pick a pair`);
  } catch (e) {
    say(`error: cannot load model.onnx: ${e.message}`);
    throw e;
  }
})(), runUrls };
