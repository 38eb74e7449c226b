// Spherical harmonics direction encoding (instant-ngp / tiny-cuda-nn
// "SphericalHarmonics"), forward only: directions are not learned.
//
// Per sample s, the direction (x, y, z) = dirs[s * in_stride + 0..3] and
// the degree D (1..=4: D bands l = 0..D-1, D^2 values):
//   out[s * out_stride + out_offset + k] = Y_k(x, y, z),   k = 0..D^2
// with Y_k the real spherical harmonics in tiny-cuda-nn's order and sign
// convention (k = l^2 + l + m; Condon-Shortley phase, so the odd-m terms
// carry a minus sign), written as the polynomials tiny-cuda-nn evaluates
// (x2 = x x etc.; Sloan, "Stupid SH tricks", appendix A1):
//   Y_0  =  1/(2 sqrt(pi))                          =  0.28209479177387814
//   Y_1  = -sqrt(3)/(2 sqrt(pi)) y,  Y_2 = +.. z,  Y_3 = -.. x   (0.48860251190291987)
//   Y_4  =  sqrt(15)/(2 sqrt(pi)) xy                (1.0925484305920792)
//   Y_5  = -sqrt(15)/(2 sqrt(pi)) yz
//   Y_6  =  sqrt(5)/(4 sqrt(pi)) (3 z2 - 1)         (0.94617469575755997 z2 - 0.31539156525251999)
//   Y_7  = -sqrt(15)/(2 sqrt(pi)) xz
//   Y_8  =  sqrt(15)/(4 sqrt(pi)) (x2 - y2)         (0.54627421529603959)
//   Y_9  =  sqrt(70)/(8 sqrt(pi)) y (-3 x2 + y2)    (0.59004358992664352)
//   Y_10 =  sqrt(105)/(2 sqrt(pi)) xy z             (2.8906114426405538)
//   Y_11 =  sqrt(42)/(8 sqrt(pi)) y (1 - 5 z2)      (0.45704579946446572)
//   Y_12 =  sqrt(7)/(4 sqrt(pi)) z (5 z2 - 3)       (0.3731763325901154)
//   Y_13 =  sqrt(42)/(8 sqrt(pi)) x (1 - 5 z2)
//   Y_14 =  sqrt(105)/(4 sqrt(pi)) z (x2 - y2)      (1.4453057213202769)
//   Y_15 =  sqrt(70)/(8 sqrt(pi)) x (-x2 + 3 y2)
//
// Input convention: tiny-cuda-nn maps its inputs from [0, 1] to [-1, 1]
// first (instant-ngp stores directions as (d + 1) / 2); here the input IS
// the direction, components in [-1, 1], and it is NOT normalised: the
// polynomials are evaluated at (x, y, z) as given. For a unit vector they
// are the orthonormal real SH basis; callers pass unit directions (ray
// directions are normalised where rays are made). A direction that is unit
// to f32 rounding (|d| = 1 +- a few ulp) changes the values by that same
// relative order, which is below the encoding's own rounding.
//
// One invocation per sample, grid-stride; samples are independent.
// Non-finite input propagates into that sample's outputs.

override WORKGROUP_SIZE: u32 = 64u;

struct ShParams {
    n: u32,          // samples
    degree: u32,     // 1..=4 (the host checks)
    in_stride: u32,  // floats between consecutive directions (>= 3)
    out_stride: u32, // floats between consecutive output rows (>= out_offset + degree^2)
    out_offset: u32, // first output float of a row (lets the encoding land inside a wider row)
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

@group(0) @binding(0) var<storage, read> sh_dirs: array<f32>;
@group(0) @binding(1) var<storage, read_write> sh_out: array<f32>;
@group(0) @binding(2) var<uniform> sh_params: ShParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn encode(@builtin(global_invocation_id) gid: vec3<u32>,
          @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    let degree = sh_params.degree;
    for (var s = gid.x; s < sh_params.n; s += stride) {
        let src = s * sh_params.in_stride;
        let x = sh_dirs[src];
        let y = sh_dirs[src + 1u];
        let z = sh_dirs[src + 2u];
        let o = s * sh_params.out_stride + sh_params.out_offset;
        let xy = x * y;
        let xz = x * z;
        let yz = y * z;
        let x2 = x * x;
        let y2 = y * y;
        let z2 = z * z;
        sh_out[o] = 0.28209479177387814;
        if (degree >= 2u) {
            sh_out[o + 1u] = -0.48860251190291987 * y;
            sh_out[o + 2u] = 0.48860251190291987 * z;
            sh_out[o + 3u] = -0.48860251190291987 * x;
        }
        if (degree >= 3u) {
            sh_out[o + 4u] = 1.0925484305920792 * xy;
            sh_out[o + 5u] = -1.0925484305920792 * yz;
            sh_out[o + 6u] = 0.94617469575755997 * z2 - 0.31539156525251999;
            sh_out[o + 7u] = -1.0925484305920792 * xz;
            sh_out[o + 8u] = 0.54627421529603959 * x2 - 0.54627421529603959 * y2;
        }
        if (degree >= 4u) {
            sh_out[o + 9u] = 0.59004358992664352 * y * (-3.0 * x2 + y2);
            sh_out[o + 10u] = 2.8906114426405538 * xy * z;
            sh_out[o + 11u] = 0.45704579946446572 * y * (1.0 - 5.0 * z2);
            sh_out[o + 12u] = 0.3731763325901154 * z * (5.0 * z2 - 3.0);
            sh_out[o + 13u] = 0.45704579946446572 * x * (1.0 - 5.0 * z2);
            sh_out[o + 14u] = 1.4453057213202769 * z * (x2 - y2);
            sh_out[o + 15u] = 0.59004358992664352 * x * (-x2 + 3.0 * y2);
        }
    }
}
