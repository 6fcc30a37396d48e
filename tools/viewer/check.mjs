// What a user sees of a glTF in a web viewer: three.js's GLTFLoader in a headless Chromium (software WebGL,
// SwiftShader), as tests/test_web_viewer.py runs it:
//
//     node tools/viewer/check.mjs MODEL.glb|MODEL.gltf OUT.json
//
// Draco and meshopt geometry is decoded by three.js's DRACOLoader and MeshoptDecoder. Records, per mesh, the occlusion map three.js wired (material.aoMap, its UV channel, the geometry's UV
// sets), the vertex colours (COLOR_0 -> geometry.color with material.vertexColors) and the thickness map
// (KHR_materials_volume -> MeshPhysicalMaterial.thicknessMap, its channel, thickness); then renders the
// model under hemisphere light three times: as loaded, with AO off (aoMap and vertex colours removed), and
// the AO itself (a basic material showing the aoMap or the colours), and writes the three images' pixels
// (RGBA, base64) for the test to compare: AO on and off must differ exactly where the AO is below 1.
import { readFileSync, writeFileSync } from "node:fs";
import { dirname, join, resolve, basename } from "node:path";
import { fileURLToPath } from "node:url";
import chromium from "@sparticuz/chromium";
import puppeteer from "puppeteer-core";

const [model, out] = process.argv.slice(2);
const here = dirname(fileURLToPath(import.meta.url));
const folder = dirname(resolve(model));
const ORIGIN = "http://aobake.test";
const SIZE = 256;

const page_html = `<!doctype html><html><body style="margin:0">
<canvas id="c" width="${SIZE}" height="${SIZE}"></canvas>
<script type="importmap">{"imports": {"three": "${ORIGIN}/three/build/three.module.js",
  "three/addons/": "${ORIGIN}/three/examples/jsm/"}}</script>
<script type="module">
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { DRACOLoader } from "three/addons/loaders/DRACOLoader.js";
import { MeshoptDecoder } from "three/addons/libs/meshopt_decoder.module.js";
window.run = async (url) => {
  // compressed outputs (--compress draco|meshopt) load through three.js's own decoders, as a web page does
  const draco = new DRACOLoader().setDecoderPath("${ORIGIN}/three/examples/jsm/libs/draco/gltf/");
  const gltf = await new GLTFLoader().setDRACOLoader(draco).setMeshoptDecoder(MeshoptDecoder).loadAsync(url);
  const renderer = new THREE.WebGLRenderer({ canvas: document.getElementById("c"), preserveDrawingBuffer: true });
  renderer.setSize(${SIZE}, ${SIZE}, false);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0, 0, 0);
  scene.add(gltf.scene);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x888888, 3.0));
  const box = new THREE.Box3().setFromObject(gltf.scene);
  const centre = box.getCenter(new THREE.Vector3()), size = box.getSize(new THREE.Vector3()).length();
  const camera = new THREE.PerspectiveCamera(40, 1, size / 100, size * 10);
  camera.position.copy(centre).add(new THREE.Vector3(0.6, 0.5, 0.8).normalize().multiplyScalar(size * 1.2));
  camera.lookAt(centre);
  const meshes = [];
  gltf.scene.traverse((o) => { if (o.isMesh) meshes.push(o); });
  const info = meshes.map((m) => ({
    name: m.name, aoMap: !!m.material.aoMap, aoChannel: m.material.aoMap ? m.material.aoMap.channel : null,
    uvSets: Object.keys(m.geometry.attributes).filter((a) => /^uv\\d*$/.test(a)).sort(),
    color: !!m.geometry.attributes.color, vertexColors: !!m.material.vertexColors,
    metalness: m.material.metalness, roughness: m.material.roughness,
    thicknessMap: !!m.material.thicknessMap, thickness: m.material.thickness === undefined ? null : m.material.thickness,
    thicknessChannel: m.material.thicknessMap ? m.material.thicknessMap.channel : null,
    physical: !!m.material.isMeshPhysicalMaterial,
  }));
  const grab = () => {
    renderer.render(scene, camera);
    const gl = renderer.getContext();
    const pixels = new Uint8Array(${SIZE} * ${SIZE} * 4);
    gl.readPixels(0, 0, ${SIZE}, ${SIZE}, gl.RGBA, gl.UNSIGNED_BYTE, pixels);
    let s = "";
    for (let i = 0; i < pixels.length; i += 8192) s += String.fromCharCode.apply(null, pixels.subarray(i, i + 8192));
    return btoa(s);
  };
  const on = grab();
  const saved = meshes.map((m) => m.material);
  meshes.forEach((m) => {
    const bare = m.material.clone();
    bare.aoMap = null; bare.vertexColors = false; bare.needsUpdate = true;
    m.material = bare;
  });
  const off = grab();
  scene.background = new THREE.Color(1, 1, 1);
  meshes.forEach((m, i) => {
    const was = saved[i];
    m.material = new THREE.MeshBasicMaterial({ map: was.aoMap || null, vertexColors: !!was.vertexColors,
                                               color: 0xffffff, side: was.side });
  });
  const ao = grab();
  return { info, on, off, ao, size: ${SIZE} };
};
window.ready = true;
</script></body></html>`;

const types = { ".js": "text/javascript", ".mjs": "text/javascript", ".glb": "model/gltf-binary",
                ".gltf": "model/gltf+json", ".bin": "application/octet-stream", ".png": "image/png",
                ".jpg": "image/jpeg", ".html": "text/html", ".wasm": "application/wasm" };
const browser = await puppeteer.launch({ executablePath: await chromium.executablePath(), args: chromium.args,
                                         headless: true });
try {
  const page = await browser.newPage();
  const errors = [];
  page.on("pageerror", (e) => errors.push(String(e)));
  page.on("console", (m) => { if (m.type() === "error") errors.push(m.text()); });
  await page.setRequestInterception(true);
  page.on("request", (request) => {
    const url = new URL(request.url());
    if (url.origin !== ORIGIN) return request.abort();
    const path = decodeURIComponent(url.pathname);
    const file = path === "/index.html" ? null : path.startsWith("/three/")
      ? join(here, "node_modules", path) : join(folder, path.slice("/model/".length));
    try {
      const body = file === null ? page_html : readFileSync(file);
      const ext = (file || "x.html").slice((file || "x.html").lastIndexOf("."));
      request.respond({ status: 200, contentType: types[ext] || "application/octet-stream", body });
    } catch (e) {
      request.respond({ status: 404, body: "" });
    }
  });
  await page.goto(`${ORIGIN}/index.html`);
  await page.waitForFunction("window.ready === true");
  const result = await page.evaluate((url) => window.run(url), `${ORIGIN}/model/${encodeURIComponent(basename(model))}`);
  result.errors = errors;
  writeFileSync(out, JSON.stringify(result));
} finally {
  await browser.close();
}
