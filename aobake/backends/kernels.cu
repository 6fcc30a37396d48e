// The CUDA kernels of aobake's CUDA backend (aobake/backends/cuda_kernels.py compiles this file with
// NVRTC, --fmad=false). See that module for what each kernel is.
#define STACK 96
extern "C" {

__device__ inline unsigned long long expand_bits(unsigned int v) {
    unsigned long long x = v & 0x1fffff;  // 21 bits per axis
    x = (x | x << 32) & 0x1f00000000ffffULL;
    x = (x | x << 16) & 0x1f0000ff0000ffULL;
    x = (x | x << 8) & 0x100f00f00f00f00fULL;
    x = (x | x << 4) & 0x10c30c30c30c30c3ULL;
    x = (x | x << 2) & 0x1249249249249249ULL;
    return x;
}

__global__ void morton(const float* tri, int n, float lox, float loy, float loz, float inv,
                       unsigned long long* key) {
    int t = blockIdx.x * blockDim.x + threadIdx.x;
    if (t >= n) return;
    const float* v = tri + 9 * t;
    float c[3];
    for (int a = 0; a < 3; a++) c[a] = (v[a] + v[3 + a] + v[6 + a]) / 3.0f;
    unsigned int q[3];
    float lo[3] = {lox, loy, loz};
    for (int a = 0; a < 3; a++) {
        float f = (c[a] - lo[a]) * inv;
        f = fminf(fmaxf(f, 0.0f), 1.0f);
        q[a] = (unsigned int)(f * 2097151.0f);
    }
    key[t] = expand_bits(q[0]) << 2 | expand_bits(q[1]) << 1 | expand_bits(q[2]);
}

__device__ inline int delta(const unsigned long long* key, int n, int i, int j) {
    if (j < 0 || j >= n) return -1;
    unsigned long long a = key[i], b = key[j];
    if (a == b) return 64 + __clz(i ^ j);  // equal codes: the index breaks the tie
    return __clzll(a ^ b);
}

// Internal node i of n - 1 (Karras 2012); children >= n - 1 are leaves (leaf = child - (n - 1)).
__global__ void hierarchy(const unsigned long long* key, int n, int* left, int* right, int* parent) {
    int i = blockIdx.x * blockDim.x + threadIdx.x;
    if (i >= n - 1) return;
    int d = (delta(key, n, i, i + 1) - delta(key, n, i, i - 1)) >= 0 ? 1 : -1;
    int dmin = delta(key, n, i, i - d);
    int lmax = 2;
    while (delta(key, n, i, i + lmax * d) > dmin) lmax *= 2;
    int l = 0;
    for (int t = lmax / 2; t >= 1; t /= 2)
        if (delta(key, n, i, i + (l + t) * d) > dmin) l += t;
    int j = i + l * d;
    int dnode = delta(key, n, i, j);
    int s = 0;
    int span = l;
    for (int t = (span + 1) / 2; ; t = (t + 1) / 2) {
        if (delta(key, n, i, i + (s + t) * d) > dnode) s += t;
        if (t == 1) break;
    }
    int g = i + s * d + (d < 0 ? -1 : 0);
    int lo = i < j ? i : j, hi = i < j ? j : i;
    int a = (lo == g) ? (n - 1) + g : g;
    int b = (hi == g + 1) ? (n - 1) + g + 1 : g + 1;
    left[i] = a;
    right[i] = b;
    parent[a] = i;
    parent[b] = i;
}

// Leaf boxes, then each internal node's once both children are done (the second to arrive computes it).
__global__ void refit(const float* tri, const long long* order, int n, const int* left, const int* right,
                      const int* parent, int* arrived, float* box) {
    int t = blockIdx.x * blockDim.x + threadIdx.x;
    if (t >= n) return;
    int node = (n - 1) + t;
    const float* v = tri + 9 * order[t];
    for (int a = 0; a < 3; a++) {
        box[6 * node + a] = fminf(fminf(v[a], v[3 + a]), v[6 + a]);
        box[6 * node + 3 + a] = fmaxf(fmaxf(v[a], v[3 + a]), v[6 + a]);
    }
    if (n == 1) return;
    __threadfence();
    int p = parent[node];
    while (p >= 0) {
        if (atomicAdd(&arrived[p], 1) == 0) return;  // the first child to arrive leaves the work to the other
        __threadfence();
        int a = left[p], b = right[p];
        for (int k = 0; k < 3; k++) {  // (read past L1: the other child was written by another thread)
            box[6 * p + k] = fminf(__ldcg(&box[6 * a + k]), __ldcg(&box[6 * b + k]));
            box[6 * p + 3 + k] = fmaxf(__ldcg(&box[6 * a + 3 + k]), __ldcg(&box[6 * b + 3 + k]));
        }
        __threadfence();
        p = parent[p];
    }
}

__device__ inline float box_d2(const float* b, float x, float y, float z) {
    float dx = fmaxf(fmaxf(b[0] - x, x - b[3]), 0.0f);
    float dy = fmaxf(fmaxf(b[1] - y, y - b[4]), 0.0f);
    float dz = fmaxf(fmaxf(b[2] - z, z - b[5]), 0.0f);
    return dx * dx + dy * dy + dz * dz;
}

// Squared distance from p to triangle abc (Ericson, Real-Time Collision Detection 5.1.5).
__device__ float tri_d2(const float* v, float px, float py, float pz) {
    float ax = v[0], ay = v[1], az = v[2], bx = v[3], by = v[4], bz = v[5], cx = v[6], cy = v[7], cz = v[8];
    float abx = bx - ax, aby = by - ay, abz = bz - az, acx = cx - ax, acy = cy - ay, acz = cz - az;
    float apx = px - ax, apy = py - ay, apz = pz - az;
    float d1 = abx * apx + aby * apy + abz * apz, d2 = acx * apx + acy * apy + acz * apz;
    float qx, qy, qz;
    if (d1 <= 0.0f && d2 <= 0.0f) { qx = ax; qy = ay; qz = az; }
    else {
        float bpx = px - bx, bpy = py - by, bpz = pz - bz;
        float d3 = abx * bpx + aby * bpy + abz * bpz, d4 = acx * bpx + acy * bpy + acz * bpz;
        float cpx = px - cx, cpy = py - cy, cpz = pz - cz;
        float d5 = abx * cpx + aby * cpy + abz * cpz, d6 = acx * cpx + acy * cpy + acz * cpz;
        float vc = d1 * d4 - d3 * d2, vb = d5 * d2 - d1 * d6, va = d3 * d6 - d5 * d4;
        if (d3 >= 0.0f && d4 <= d3) { qx = bx; qy = by; qz = bz; }
        else if (d6 >= 0.0f && d5 <= d6) { qx = cx; qy = cy; qz = cz; }
        else if (vc <= 0.0f && d1 >= 0.0f && d3 <= 0.0f) {
            float w = d1 / (d1 - d3); qx = ax + w * abx; qy = ay + w * aby; qz = az + w * abz; }
        else if (vb <= 0.0f && d2 >= 0.0f && d6 <= 0.0f) {
            float w = d2 / (d2 - d6); qx = ax + w * acx; qy = ay + w * acy; qz = az + w * acz; }
        else if (va <= 0.0f && (d4 - d3) >= 0.0f && (d5 - d6) >= 0.0f) {
            float w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
            qx = bx + w * (cx - bx); qy = by + w * (cy - by); qz = bz + w * (cz - bz); }
        else {
            float den = 1.0f / (va + vb + vc), v2 = vb * den, w2 = vc * den;
            qx = ax + abx * v2 + acx * w2; qy = ay + aby * v2 + acy * w2; qz = az + abz * v2 + acz * w2; }
    }
    float dx = px - qx, dy = py - qy, dz = pz - qz;
    return dx * dx + dy * dy + dz * dz;
}

__global__ void closest(const float* tri, const long long* order, int n, const int* left, const int* right,
                        const float* box, const float* points, int m, float limit, float* out) {
    int q = blockIdx.x * blockDim.x + threadIdx.x;
    if (q >= m) return;
    float x = points[3 * q], y = points[3 * q + 1], z = points[3 * q + 2];
    float best = limit * limit;
    if (n == 1) {
        out[q] = sqrtf(fminf(best, tri_d2(tri + 9 * order[0], x, y, z)));
        return;
    }
    int stack[STACK];
    int top = 0;
    stack[top++] = 0;
    while (top > 0) {
        int node = stack[--top];
        if (node >= n - 1) {
            float d = tri_d2(tri + 9 * order[node - (n - 1)], x, y, z);
            if (d < best) best = d;
            continue;
        }
        if (box_d2(box + 6 * node, x, y, z) >= best) continue;
        int a = left[node], b = right[node];
        float da = box_d2(box + 6 * a, x, y, z), db = box_d2(box + 6 * b, x, y, z);
        if (da > db) { int t = a; a = b; b = t; float s = da; da = db; db = s; }
        if (db < best && top < STACK) stack[top++] = b;
        if (da < best && top < STACK) stack[top++] = a;
    }
    out[q] = sqrtf(best);
}

// The generalized winding number (Barill et al. 2018, "Fast winding numbers for soups and clouds"), first
// order: each node holds the sum of its triangles' area vectors and their area-weighted centroid, summed
// bottom-up as refit's boxes are; a query takes a node's dipole term where it lies more than beta times
// the node's radius (its centroid to the farthest box corner) from the centroid, and the exact solid
// angle (Van Oosterom and Strackee 1983) of each leaf it reaches.  double on float32 corners.
__global__ void moments(const float* tri, const long long* order, int n, const int* left, const int* right,
                        const int* parent, int* arrived, double* mom) {
    int t = blockIdx.x * blockDim.x + threadIdx.x;
    if (t >= n) return;
    int node = (n - 1) + t;
    const float* v = tri + 9 * order[t];
    double e1x = (double)v[3] - v[0], e1y = (double)v[4] - v[1], e1z = (double)v[5] - v[2];
    double e2x = (double)v[6] - v[0], e2y = (double)v[7] - v[1], e2z = (double)v[8] - v[2];
    double nx = 0.5 * (e1y * e2z - e1z * e2y), ny = 0.5 * (e1z * e2x - e1x * e2z), nz = 0.5 * (e1x * e2y - e1y * e2x);
    double area = sqrt(nx * nx + ny * ny + nz * nz);
    double* m = mom + 7 * node;
    m[0] = nx; m[1] = ny; m[2] = nz;
    for (int a = 0; a < 3; a++) m[3 + a] = area * (((double)v[a] + v[3 + a]) + v[6 + a]) / 3.0;
    m[6] = area;
    if (n == 1) return;
    __threadfence();
    int p = parent[node];
    while (p >= 0) {
        if (atomicAdd(&arrived[p], 1) == 0) return;  // (as refit: the second child to arrive sums)
        __threadfence();
        int a = left[p], b = right[p];
        for (int k = 0; k < 7; k++) mom[7 * p + k] = __ldcg(&mom[7 * a + k]) + __ldcg(&mom[7 * b + k]);
        __threadfence();
        p = parent[p];
    }
}

__device__ inline double solid_angle(const float* v, double x, double y, double z) {
    double ax = v[0] - x, ay = v[1] - y, az = v[2] - z;
    double bx = v[3] - x, by = v[4] - y, bz = v[5] - z;
    double cx = v[6] - x, cy = v[7] - y, cz = v[8] - z;
    double la = sqrt(ax * ax + ay * ay + az * az), lb = sqrt(bx * bx + by * by + bz * bz);
    double lc = sqrt(cx * cx + cy * cy + cz * cz);
    double det = ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx);
    double den = la * lb * lc + (ax * bx + ay * by + az * bz) * lc + (ax * cx + ay * cy + az * cz) * lb
               + (bx * cx + by * cy + bz * cz) * la;
    return 2.0 * atan2(det, den);
}

__device__ inline double dipole(const double* m, const float* b, double x, double y, double z, double beta2,
                                bool force, bool* far) {
    double cx, cy, cz;
    if (m[6] > 0.0) { cx = m[3] / m[6]; cy = m[4] / m[6]; cz = m[5] / m[6]; }
    else { cx = 0.5 * ((double)b[0] + b[3]); cy = 0.5 * ((double)b[1] + b[4]); cz = 0.5 * ((double)b[2] + b[5]); }
    double rx = fmax(cx - b[0], b[3] - cx), ry = fmax(cy - b[1], b[4] - cy), rz = fmax(cz - b[2], b[5] - cz);
    double dx = cx - x, dy = cy - y, dz = cz - z;
    double d2 = dx * dx + dy * dy + dz * dz;
    *far = force || d2 > beta2 * (rx * rx + ry * ry + rz * rz);
    return *far && d2 > 0.0 ? (m[0] * dx + m[1] * dy + m[2] * dz) / (d2 * sqrt(d2)) : 0.0;
}

__global__ void winding(const float* tri, const long long* order, int n, const int* left, const int* right,
                        const float* box, const double* mom, const double* points, int m, double beta,
                        double* out) {
    int q = blockIdx.x * blockDim.x + threadIdx.x;
    if (q >= m) return;
    double x = points[3 * q], y = points[3 * q + 1], z = points[3 * q + 2];
    double omega = 0.0, beta2 = beta * beta;
    int stack[STACK];
    int top = 0;
    stack[top++] = 0;  // (one triangle: node 0 is its leaf)
    while (top > 0) {
        int node = stack[--top];
        if (node >= n - 1) { omega += solid_angle(tri + 9 * order[node - (n - 1)], x, y, z); continue; }
        bool far;  // (a full stack, never at a BVH's depths, takes the dipole rather than losing the subtree)
        omega += dipole(mom + 7 * node, box + 6 * node, x, y, z, beta2, top >= STACK - 1, &far);
        if (!far) { stack[top++] = left[node]; stack[top++] = right[node]; }
    }
    out[q] = omega / (4.0 * 3.141592653589793);
}

__device__ inline unsigned int mix(unsigned int x) {  // a 32-bit integer hash (lowbias32)
    x ^= x >> 16; x *= 0x7feb352dU; x ^= x >> 15; x *= 0x846ca68bU; x ^= x >> 16;
    return x;
}

__device__ inline bool box_hit(const float* b, float ox, float oy, float oz, float ix, float iy, float iz,
                               float tmax) {
    float t0 = (b[0] - ox) * ix, t1 = (b[3] - ox) * ix;
    float lo = fminf(t0, t1), hi = fmaxf(t0, t1);
    t0 = (b[1] - oy) * iy; t1 = (b[4] - oy) * iy;
    lo = fmaxf(lo, fminf(t0, t1)); hi = fminf(hi, fmaxf(t0, t1));
    t0 = (b[2] - oz) * iz; t1 = (b[5] - oz) * iz;
    lo = fmaxf(lo, fminf(t0, t1)); hi = fminf(hi, fmaxf(t0, t1));
    return hi >= fmaxf(lo, 0.0f) && lo <= tmax;
}

// 1 / d, with a zero component taken as a tiny one of its sign: a ray along an axis whose origin lies on a
// box's face (a vertex sample, on its corner) then crosses that slab instead of reading 0 * inf = NaN there.
__device__ inline float safe_inv(float d) {
    return 1.0f / (fabsf(d) > 1e-20f ? d : copysignf(1e-20f, d));
}

// Moller-Trumbore: where along the ray o + t d it crosses triangle v (either side); -1 where it misses.
__device__ inline float tri_t(const float* v, float ox, float oy, float oz, float dx, float dy, float dz) {
    float e1x = v[3] - v[0], e1y = v[4] - v[1], e1z = v[5] - v[2];
    float e2x = v[6] - v[0], e2y = v[7] - v[1], e2z = v[8] - v[2];
    float px = dy * e2z - dz * e2y, py = dz * e2x - dx * e2z, pz = dx * e2y - dy * e2x;
    float det = e1x * px + e1y * py + e1z * pz;
    if (fabsf(det) < 1e-20f) return -1.0f;
    float inv = 1.0f / det;
    float sx = ox - v[0], sy = oy - v[1], sz = oz - v[2];
    float u = (sx * px + sy * py + sz * pz) * inv;
    if (u < 0.0f || u > 1.0f) return -1.0f;
    float qx = sy * e1z - sz * e1y, qy = sz * e1x - sx * e1z, qz = sx * e1y - sy * e1x;
    float w = (dx * qx + dy * qy + dz * qz) * inv;
    if (w < 0.0f || u + w > 1.0f) return -1.0f;
    return (e2x * qx + e2y * qy + e2z * qz) * inv;
}

// Does the ray o + t d, tmin < t < tmax (tmin >= 0), cross triangle v (either side)?
__device__ inline bool tri_hit(const float* v, float ox, float oy, float oz, float dx, float dy, float dz,
                               float tmin, float tmax) {
    float t = tri_t(v, ox, oy, oz, dx, dy, dz);
    return t > tmin && t < tmax;
}

// splitmix64's finaliser (estimators.raytrace._mix), for the rays drawn from a hash of a sample's key.
__device__ inline unsigned long long mix64(unsigned long long z) {
    z = z + 0x9E3779B97F4A7C15ULL;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

// The hidden samples (analysis.hidden.hidden_samples): the first face the ray from p + offset n along n
// meets, either side, at any distance; hidden (1) where that face looks along the ray (a back face: p lies
// inside a solid) or lies nearer than ``first``.
__global__ void hidden(const float* tri, const long long* order, int n, const int* left, const int* right,
                       const float* box, const double* points, const double* normals, const double* center,
                       const long long* rows, int m, float offset, float first, unsigned char* out) {
    int q = blockIdx.x * blockDim.x + threadIdx.x;
    if (q >= m) return;
    long long i = rows[q];
    float dx = (float)normals[3 * i], dy = (float)normals[3 * i + 1], dz = (float)normals[3 * i + 2];
    float ox = (float)(points[3 * i] + normals[3 * i] * offset - center[0]);  // (the CPU's order: p + n o - c)
    float oy = (float)(points[3 * i + 1] + normals[3 * i + 1] * offset - center[1]);
    float oz = (float)(points[3 * i + 2] + normals[3 * i + 2] * offset - center[2]);
    float ix = safe_inv(dx), iy = safe_inv(dy), iz = safe_inv(dz);
    float best = 3.0e38f;
    long long face = -1;
    int stack[STACK];
    int top = 0;
    stack[top++] = 0;
    while (top > 0) {
        int node = stack[--top];
        if (n == 1 || node >= n - 1) {
            long long f = order[n == 1 ? 0 : node - (n - 1)];
            float t = tri_t(tri + 9 * f, ox, oy, oz, dx, dy, dz);
            if (t >= 0.0f && t < best) { best = t; face = f; }  // (from 0 on, as Embree's tnear)
            continue;
        }
        if (!box_hit(box + 6 * node, ox, oy, oz, ix, iy, iz, best)) continue;
        if (top < STACK - 1) { stack[top++] = left[node]; stack[top++] = right[node]; }
    }
    unsigned char found = 0;
    if (face >= 0) {
        const float* v = tri + 9 * face;
        double e1x = v[3] - v[0], e1y = v[4] - v[1], e1z = v[5] - v[2];
        double e2x = v[6] - v[0], e2y = v[7] - v[1], e2z = v[8] - v[2];
        double facing = (e1y * e2z - e1z * e2y) * normals[3 * i] + (e1z * e2x - e1x * e2z) * normals[3 * i + 1]
                        + (e1x * e2y - e1y * e2x) * normals[3 * i + 2];
        found = (facing > 0.0 || best < first) ? 1 : 0;
    }
    out[q] = found;
}

// The share of ``rays`` cosine-weighted rays (stratified on a side x side grid when rays is a square,
// jittered by a counter hash of (seed, sample, ray): deterministic) that leave p within ``radius``.
// ``by_key``: the jitter is instead estimators.raytrace.point_uniforms' (splitmix64 of ``seed`` and of
// ``keys[q]``, the sample's key: estimators.raytrace.point_keys), bit for bit, so the same point gets the
// same rays as on the CPU; ``want_bent``: ``bent[q]`` the sum of the escaping directions too.
__global__ void visible(const float* tri, const long long* order, int n, const int* left, const int* right,
                        const float* box, const double* points, const double* normals, const double* lifts,
                        const long long* rows, int m,
                        int rays, int side, float radius, float offset, float near, unsigned int seed,
                        const long long* keys, int by_key, int want_bent, double* bent, double* out) {
    int q = blockIdx.x * blockDim.x + threadIdx.x;
    if (q >= m) return;
    long long i = rows[q];
    unsigned long long h = (unsigned long long)seed;
    if (by_key) h = mix64(mix64(h) ^ (unsigned long long)keys[q]);
    double sx = 0.0, sy = 0.0, sz = 0.0;
    double nx = normals[3 * i], ny = normals[3 * i + 1], nz = normals[3 * i + 2];
    double hx = fabs(nx) < 0.9 ? 1.0 : 0.0, hy = fabs(nx) < 0.9 ? 0.0 : 1.0, hz = 0.0;
    double tx = ny * hz - nz * hy, ty = nz * hx - nx * hz, tz = nx * hy - ny * hx;
    double tl = sqrt(tx * tx + ty * ty + tz * tz);
    tx /= tl; ty /= tl; tz /= tl;
    double bx = ny * tz - nz * ty, by = nz * tx - nx * tz, bz = nx * ty - ny * tx;
    // lifted along ``lifts`` (estimators.raytrace.lift_directions), as the CPU's rays are
    float ox = (float)(points[3 * i] + lifts[3 * i] * offset * radius);
    float oy = (float)(points[3 * i + 1] + lifts[3 * i + 1] * offset * radius);
    float oz = (float)(points[3 * i + 2] + lifts[3 * i + 2] * offset * radius);
    int open = 0;
    int stack[STACK];
    for (int j = 0; j < rays; j++) {
        double r1, r2;
        if (by_key) {
            r1 = (mix64(h ^ (unsigned long long)(2 * j + 1)) >> 11) * (1.0 / 9007199254740992.0);
            r2 = (mix64(h ^ (unsigned long long)(2 * j + 2)) >> 11) * (1.0 / 9007199254740992.0);
        } else {
            unsigned int a = mix((unsigned int)i * 0x9e3779b9U ^ mix((unsigned int)j + seed * 0x85ebca6bU));
            unsigned int b = mix(a ^ 0x27d4eb2dU);
            r1 = (a >> 8) * (1.0 / 16777216.0); r2 = (b >> 8) * (1.0 / 16777216.0);
        }
        double u1 = side ? (j / side + r1) / side : r1, u2 = side ? (j % side + r2) / side : r2;
        double r = sqrt(u1), phi = 6.283185307179586 * u2, z = sqrt(fmax(1.0 - u1, 0.0));
        float dx = (float)(r * cos(phi) * tx + r * sin(phi) * bx + z * nx);
        float dy = (float)(r * cos(phi) * ty + r * sin(phi) * by + z * ny);
        float dz = (float)(r * cos(phi) * tz + r * sin(phi) * bz + z * nz);
        float ix = safe_inv(dx), iy = safe_inv(dy), iz = safe_inv(dz);
        bool hit = false;
        if (n == 1) {
            hit = tri_hit(tri + 9 * order[0], ox, oy, oz, dx, dy, dz, near * radius, radius);
        } else {
            int top = 0;
            stack[top++] = 0;
            while (top > 0 && !hit) {
                int node = stack[--top];
                if (node >= n - 1) {
                    hit = tri_hit(tri + 9 * order[node - (n - 1)], ox, oy, oz, dx, dy, dz, near * radius, radius);
                    continue;
                }
                if (!box_hit(box + 6 * node, ox, oy, oz, ix, iy, iz, radius)) continue;
                if (top < STACK - 1) { stack[top++] = left[node]; stack[top++] = right[node]; }
            }
        }
        open += hit ? 0 : 1;
        if (want_bent && !hit) { sx += dx; sy += dy; sz += dz; }
    }
    if (want_bent) { bent[3 * q] = sx; bent[3 * q + 1] = sy; bent[3 * q + 2] = sz; }
    out[q] = (double)open / rays;
}

__device__ inline double trilinear_at(double x, double y, double z, const long long* shape, const long long* cells,
                                      int ncells, const int* lookup, int nlookup, const long long* corners,
                                      const double* values) {
    long long nx = shape[0], ny = shape[1], nz = shape[2];
    double fx = floor(x), fy = floor(y), fz = floor(z);
    long long i = (long long)fx, j = (long long)fy, k = (long long)fz;
    if (i < 0 || j < 0 || k < 0 || i >= nx - 1 || j >= ny - 1 || k >= nz - 1) return nan("");
    long long key = i + nx * (j + ny * k);
    long long row;
    if (nlookup) {
        row = lookup[key];
    } else {
        long long lo = 0, hi = ncells;
        while (lo < hi) { long long mid = (lo + hi) / 2; if (cells[mid] < key) lo = mid + 1; else hi = mid; }
        row = (lo < ncells && cells[lo] == key) ? lo : -1;
    }
    if (row < 0) return nan("");
    double tx = x - fx, ty = y - fy, tz = z - fz;
    const long long* c = corners + 8 * row;
    double x00 = values[c[0]] * (1 - tx) + values[c[1]] * tx;
    double x10 = values[c[2]] * (1 - tx) + values[c[3]] * tx;
    double x01 = values[c[4]] * (1 - tx) + values[c[5]] * tx;
    double x11 = values[c[6]] * (1 - tx) + values[c[7]] * tx;
    return (x00 * (1 - ty) + x10 * ty) * (1 - tz) + (x01 * (1 - ty) + x11 * ty) * tz;
}

__global__ void march(const double* points, const double* normals, const double* heights, int nh,
                      const long long* live, int m, const double* grid, const long long* shape,
                      const long long* cells, int ncells, const int* lookup, int nlookup, const long long* corners,
                      const double* values, double lift, double s, double falloff, double strength,
                      double* occ, unsigned char* done, unsigned char* missed) {  // (done: taps <= 64)
    int q = blockIdx.x * blockDim.x + threadIdx.x;
    if (q >= m) return;
    long long i = live[q];
    double total = 0.0, weight = 1.0;
    long long count = 0;
    unsigned char miss = 0;
    for (int k = 0; k < nh; k++) {
        double h = heights[k];
        double x = ((points[3 * i] + h * normals[3 * i] - grid[0]) - grid[3]) / grid[6];
        double y = ((points[3 * i + 1] + h * normals[3 * i + 1] - grid[1]) - grid[4]) / grid[6];
        double z = ((points[3 * i + 2] + h * normals[3 * i + 2] - grid[2]) - grid[5]) / grid[6];
        double d = trilinear_at(x, y, z, shape, cells, ncells, lookup, nlookup, corners, values);
        if (isnan(d)) { miss = 1; break; }
        count += 1;
        total += fmax(h * lift - d, 0.0) * (weight / s);
        weight *= falloff;
        if (!(strength * total < 1.0)) break;
    }
    occ[q] = total;
    done[q] = (unsigned char)count;
    missed[q] = miss;
}

// The screen of the hidden samples' candidates (estimators.stage._candidates), at the first read
// p + first n (march's first tap): 1 where the grid reads less than ``bar`` there, 2 where it holds no cell.
__global__ void screen(const double* points, const double* normals, const unsigned char* active, long long base,
                       int m, double first, double bar, const double* grid, const long long* shape,
                       const long long* cells, int ncells, const int* lookup, int nlookup, const long long* corners,
                       const double* values, unsigned char* out) {
    int q = blockIdx.x * blockDim.x + threadIdx.x;
    if (q >= m) return;
    long long i = base + q;  // (samples base.. of a chunk; the inactive ones are no candidates)
    if (!active[i]) { out[q] = 0; return; }
    double x = ((points[3 * i] + first * normals[3 * i] - grid[0]) - grid[3]) / grid[6];
    double y = ((points[3 * i + 1] + first * normals[3 * i + 1] - grid[1]) - grid[4]) / grid[6];
    double z = ((points[3 * i + 2] + first * normals[3 * i + 2] - grid[2]) - grid[5]) / grid[6];
    double d = trilinear_at(x, y, z, shape, cells, ncells, lookup, nlookup, corners, values);
    out[q] = isnan(d) ? 2 : (d >= bar ? 0 : 1);
}

__global__ void trace(const double* points, const double* dirs, int m, int ncones, const double* t, int nt,
                      const double* scale, const double* grid, const long long* shape, const long long* cells,
                      int ncells, const int* lookup, int nlookup, const long long* corners, const double* values,
                      double* visible, unsigned char* missed) {
    int i = blockIdx.x * blockDim.x + threadIdx.x;
    if (i >= m) return;
    const double pi = 3.141592653589793;
    unsigned char miss = 0;
    for (int k = 0; k < ncones && !miss; k++) {
        double v = 1.0;
        const double* d3 = dirs + 3 * ((long long)k * m + i);
        for (int j = 0; j < nt; j++) {
            double h = t[j];
            double x = ((points[3 * i] + h * d3[0] - grid[0]) - grid[3]) / grid[6];
            double y = ((points[3 * i + 1] + h * d3[1] - grid[1]) - grid[4]) / grid[6];
            double z = ((points[3 * i + 2] + h * d3[2] - grid[2]) - grid[5]) / grid[6];
            double d = trilinear_at(x, y, z, shape, cells, ncells, lookup, nlookup, corners, values);
            if (isnan(d)) { miss = 1; break; }
            double u = fmin(fmax(d * scale[k * nt + j], -1.0), 1.0);
            double share = 1.0 - (acos(u) - u * sqrt(1.0 - u * u)) / pi;
            if (share < v) v = share;
            if (v <= 0.0) break;
        }
        visible[(long long)k * m + i] = v;
    }
    missed[i] = miss;
}

}
