// Copies between f64 and f32 vectors, around the preconditioner's tangent products in f32
// (`backend::gpu::rounded`): u, v and the growth stretch rounded in, the product widened out.

@group(0) @binding(0) var<storage, read_write> wide: array<f64>;
@group(0) @binding(1) var<storage, read_write> narrow: array<f32>;
struct Length {
    n: u32,
}
@group(0) @binding(2) var<uniform> length: Length;

const WORKGROUP: u32 = 256u;

// The thread's position; dispatches are 2D where one dimension is not enough.
fn index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WORKGROUP;
}

@compute @workgroup_size(256)
fn round_to_f32(@builtin(global_invocation_id) gid: vec3<u32>,
                @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = index(gid, nwg);
    if i < length.n {
        narrow[i] = f32(wide[i]);
    }
}

@compute @workgroup_size(256)
fn widen_to_f64(@builtin(global_invocation_id) gid: vec3<u32>,
                @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = index(gid, nwg);
    if i < length.n {
        wide[i] = f64(narrow[i]);
    }
}
