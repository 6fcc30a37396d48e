// The reference MikkTSpace tangents of an unindexed triangle list (the oracle of aobake's tests).
// Usage: node tangents.cjs IN OUT: IN holds float32 positions, normals, uvs (9 + 9 + 6 floats a triangle,
// as three blocks), OUT gets float32 tangents, 4 a corner (xyz, w = bitangent sign).
const fs = require("node:fs");
const { generateTangents } = require("mikktspace");

const data = fs.readFileSync(process.argv[2]);
const floats = new Float32Array(data.buffer, data.byteOffset, data.byteLength / 4);
const corners = floats.length / 8;
const positions = floats.slice(0, 3 * corners);
const normals = floats.slice(3 * corners, 6 * corners);
const uvs = floats.slice(6 * corners, 8 * corners);
const tangents = generateTangents(positions, normals, uvs);
fs.writeFileSync(process.argv[3], Buffer.from(tangents.buffer, tangents.byteOffset, tangents.byteLength));
