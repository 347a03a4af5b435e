// The surface picture's pipeline (src/render/gpu.rs): vertices come projected by the host's
// camera (src/render/camera.rs) in normalised device coordinates; each fragment colours its
// interpolated value through the colour table and shades it as src/render/camera.rs `shade`.

struct Frame {
    light: vec4<f32>,
    table: array<vec4<f32>, 256>,
}

@group(0) @binding(0) var<uniform> frame: Frame;

struct Vertex {
    @location(0) position: vec3<f32>,
    @location(1) value: f32,
    @location(2) normal: vec3<f32>,
}

struct Fragment {
    @builtin(position) position: vec4<f32>,
    @location(0) value: f32,
    @location(1) normal: vec3<f32>,
}

@vertex
fn vertex_main(v: Vertex) -> Fragment {
    var out: Fragment;
    out.position = vec4<f32>(v.position, 1.0);
    out.value = v.value;
    out.normal = v.normal;
    return out;
}

// The colour at t in [0, 1], linear between entries (src/render/colour.rs `colour_at`).
fn colour_at(t: f32) -> vec3<f32> {
    let s = clamp(t, 0.0, 1.0) * 255.0;
    let i = min(u32(floor(s)), 254u);
    let w = s - f32(i);
    return mix(frame.table[i].rgb, frame.table[i + 1u].rgb, w);
}

// Lambert, lit from both sides: 0.3 + 0.7 |n · l|.
fn shade(n: vec3<f32>) -> f32 {
    return 0.3 + 0.7 * abs(dot(normalize(n), frame.light.xyz));
}

@fragment
fn fragment_main(f: Fragment) -> @location(0) vec4<f32> {
    return vec4<f32>(colour_at(f.value) * shade(f.normal), 1.0);
}
