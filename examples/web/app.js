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

// The span the colours cover: the finite values' 0.5% and 99.5% quantiles (nearest rank), as
// phasor infer --color's, so that a few wrong pixels cannot squeeze the rest into a few colours.
function ownRange(disparity) {
  const finite = Float32Array.from(disparity.filter((v) => Number.isFinite(v))).sort();
  if (finite.length === 0) return [0, 0];
  const at = (q) => finite[Math.round((finite.length - 1) * q)];
  return [at(0.005), at(0.995)];
}

const LEGEND_HEIGHT = 34;

// The colour bar under the map, from row `top` of `ctx`: the turbo ramp from lo (left) to hi
// (right), five ticks and their labels in pixels.
function drawLegend(ctx, width, top, lo, hi) {
  ctx.save();
  ctx.translate(0, top);
  ctx.fillStyle = "#181818";
  ctx.fillRect(0, 0, width, LEGEND_HEIGHT);
  const x0 = 8, x1 = width - 9;
  for (let x = x0; x <= x1; x++) {
    const [r, g, b] = turbo((x - x0) / Math.max(1, x1 - x0));
    ctx.fillStyle = `rgb(${r},${g},${b})`;
    ctx.fillRect(x, 3, 1, 10);
  }
  ctx.fillStyle = "#ebebeb";
  ctx.font = "11px system-ui, sans-serif";
  const span = hi - lo;
  const digits = span >= 20 ? 0 : span >= 2 ? 1 : 2;
  const ticks = width >= 240 ? 5 : 2;
  for (let i = 0; i < ticks; i++) {
    const x = x0 + ((x1 - x0) * i) / (ticks - 1);
    ctx.fillRect(Math.round(x), 13, 1, 4);
    const text = (lo + (span * i) / (ticks - 1)).toFixed(digits) + (i === ticks - 1 ? " px" : "");
    ctx.textAlign = i === 0 ? "left" : i === ticks - 1 ? "right" : "center";
    ctx.fillText(text, i === 0 ? x0 : i === ticks - 1 ? x1 + 1 : x, 29);
  }
  ctx.restore();
}

function draw(disparity, width, height) {
  const [lo, hi] = ownRange(disparity);
  const canvas = document.getElementById("view");
  canvas.width = width;
  canvas.height = height + LEGEND_HEIGHT;
  const ctx = canvas.getContext("2d");
  const img = ctx.createImageData(width, height);
  const span = hi > lo ? hi - lo : 1;
  for (let i = 0; i < width * height; i++) {
    const v = disparity[i];
    const [r, g, b] = Number.isFinite(v) ? turbo((v - lo) / span) : [0, 0, 0];
    img.data.set([r, g, b, 255], 4 * i);
  }
  ctx.putImageData(img, 0, 0);
  drawLegend(ctx, width, height, lo, hi);
  return [lo, hi];
}

let model = null;

// Runs the pair and draws it; returns the disparity and the milliseconds the model took. The
// browser test calls this through window.phasor.
async function run(left, right, width, height) {
  if (width < 64 || height < 64) throw new Error(`the pair is ${width}x${height}; the model needs at least 64x64`);
  const feeds = { left: planes(left, width, height), right: planes(right, width, height) };
  const started = performance.now();
  // onnxruntime-web reports no progress inside a run: the time so far says it is working
  const ticker = setInterval(() => {
    say(`running ${width}x${height}… ${((performance.now() - started) / 1000).toFixed(1)} s`);
  }, 200);
  let out;
  try {
    out = await model.session.run(feeds);
  } finally {
    clearInterval(ticker);
  }
  const ms = performance.now() - started;
  const disparity = out.disparity.data;
  const [lo, hi] = draw(disparity, width, height);
  const input = document.getElementById("input");
  input.width = width;
  input.height = height;
  input.getContext("2d").putImageData(new ImageData(new Uint8ClampedArray(left), width, height), 0, 0);
  say(`${width}x${height} in ${ms.toFixed(0)} ms (${model.provider}); disparity ${lo.toFixed(2)} to ${hi.toFixed(2)} px`);
  window.phasor.last = { disparity: Array.from(disparity), ms, provider: model.provider };
  return window.phasor.last;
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
const sample = document.getElementById("sample");
sample.addEventListener("click", async () => {
  try {
    sample.disabled = true;
    await runUrls("sample/left.png", "sample/right.png");
  } catch (e) {
    say(`error: ${e.message}`);
  } finally {
    sample.disabled = false;
  }
});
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
    sample.disabled = false;
    say(`model loaded (${model.provider}); run the sample pair, or pick a pair`);
  } catch (e) {
    say(`error: cannot load model.onnx: ${e.message}`);
    throw e;
  }
})(), runUrls };
