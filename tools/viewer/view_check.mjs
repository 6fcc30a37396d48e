// What a user sees of `aobake view`: its pages (viser's three.js client, served by the command) in a headless
// Chromium (software WebGL, SwiftShader), driven through their own controls, as tests/test_view.py runs it:
//
//     node tools/viewer/view_check.mjs PAGES.json OUT.json
//
// PAGES is a list of {"url": ..., "steps": [...]}, each step {"set": [label, value]} (a checkbox's true or
// false, or a dropdown's option, chosen by clicking them as a user does) or {"grab": name} (the 3D view's
// pixels, once they have stopped changing, as a PNG data URL; the background is transparent). OUT.json gets,
// a page each, the grabs, the console's errors and uncaught exceptions, every request the page made off
// its server's origin (refused: the viewer must work offline), and the seconds the load and each grab took.
import { readFileSync, writeFileSync } from "node:fs";
import chromium from "@sparticuz/chromium";
import puppeteer from "puppeteer-core";

const [pagesFile, out] = process.argv.slice(2);
const pages = JSON.parse(readFileSync(pagesFile, "utf8"));
const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

// the largest canvas is the 3D view (viser draws its 2D overlay on another)
const view = () => [...document.querySelectorAll("canvas")].sort((a, b) => b.width * b.height - a.width * a.height)[0];

// whether the view shows anything yet (the model arrives over the page's websocket after it loads)
const drawn = (page) => page.evaluate((f) => {
  const canvas = eval(f)(), copy = document.createElement("canvas");
  copy.width = canvas.width; copy.height = canvas.height;
  const context = copy.getContext("2d");
  context.drawImage(canvas, 0, 0);
  return context.getImageData(0, 0, copy.width, copy.height).data.some((v, i) => i % 4 === 3 && v > 0);
}, `(${view})`);
const shot = (page) => page.evaluate((f) => eval(f)().toDataURL("image/png"), `(${view})`);

async function grab(page, before) {
  // after a control changed: first the view changes (up to 30 s: the server makes the new view, the
  // client loads it), then it settles: the same pixels twice, 250 ms apart (the viewer renders on demand)
  for (let i = 0; before !== null && i < 120 && (await shot(page)) === before; i++) await sleep(250);
  let last = null;
  for (let i = 0; i < 120; i++) {
    await sleep(250);
    const now = await shot(page);
    if (now === last) return now;
    last = now;
  }
  throw new Error("the view never settled");
}

async function set(page, label, value) {
  // the control whose label reads `label`: a checkbox clicked where it differs, a dropdown opened and the
  // option clicked
  const id = await page.evaluate((text) => {
    const found = [...document.querySelectorAll("label")].find((l) => l.textContent.trim() === text);
    return found ? found.htmlFor : null;
  }, label);
  if (!id) throw new Error(`no control labelled ${label}`);
  const control = await page.$(`[id="${id}"]`);
  const kind = await control.evaluate((e) => e.type);
  if (kind === "checkbox") {
    if ((await control.evaluate((e) => e.checked)) !== value) await control.click();
    return;
  }
  await control.click();
  const option = await page.waitForFunction((text) => [...document.querySelectorAll("[role=option]")]
    .find((o) => o.textContent.trim() === text), { timeout: 10000 }, value);
  await option.asElement().click();
}

const browser = await puppeteer.launch({ executablePath: await chromium.executablePath(), args: chromium.args,
                                         headless: true });
async function visit(url, steps) {
  const started = Date.now();
  const origin = new URL(url).origin;
  const page = await browser.newPage();
  await page.setViewport({ width: 560, height: 400 });
  const errors = [], offline = [];
  page.on("pageerror", (e) => errors.push(String(e)));
  page.on("console", (m) => { if (m.type() === "error") errors.push(m.text()); });
  await page.setRequestInterception(true);
  page.on("request", (request) => {
    const where = request.url();
    if (/^(data|blob):/.test(where) || new URL(where).origin === origin) return request.continue();
    offline.push(where);
    request.abort();
  });
  await page.goto(url);
  await page.waitForSelector("canvas");
  for (let i = 0; i < 240 && !(await drawn(page)); i++) await sleep(250);
  const grabs = {}, seconds = { load: (Date.now() - started) / 1000 };
  let before = null;  // the view before the last control was set (none yet: the first load)
  for (const step of steps) {
    if (step.grab) {
      const at = Date.now();
      grabs[step.grab] = await grab(page, before);
      seconds[step.grab] = (Date.now() - at) / 1000;
      before = null;
    } else {
      before = before ?? (await shot(page));
      await set(page, ...step.set);
    }
  }
  await page.close();
  return { url, grabs, errors, offline, seconds };
}

try {
  const found = [];
  for (const { url, steps } of pages) found.push(await visit(url, steps));
  writeFileSync(out, JSON.stringify(found));
} finally {
  await browser.close();
}
