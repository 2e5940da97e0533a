// rng.wgsl: counter-based random numbers, bit-identical to src/engine/rng.rs.
// pcg3d of Jarzynski & Olano, "Hash Functions for GPU Rendering" (JCGT 2020).

fn pcg3d(v_in: vec3<u32>) -> vec3<u32> {
    var v = v_in * 1664525u + 1013904223u;
    v.x = v.x + v.y * v.z;
    v.y = v.y + v.z * v.x;
    v.z = v.z + v.x * v.y;
    v = v ^ (v >> vec3<u32>(16u));
    v.x = v.x + v.y * v.z;
    v.y = v.y + v.z * v.x;
    v.z = v.z + v.x * v.y;
    return v;
}

// Standard normal by Box-Muller from u1 in (0, 1], u2 in [0, 1), 24 bits each.
fn normal(seed: u32, counter: u32, index: u32) -> f32 {
    let h = pcg3d(vec3<u32>(seed, counter, index));
    let scale = 1.0 / 16777216.0;
    let u1 = f32((h.x >> 8u) + 1u) * scale;
    let u2 = f32(h.y >> 8u) * scale;
    return sqrt(-2.0 * log(u1)) * cos(6.2831853071795864 * u2);
}
