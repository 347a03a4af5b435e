//! Pictures of a known surface: non-empty, the object inside the frame, the same picture twice,
//! and the wgpu pipeline against the CPU rasteriser.

use sulcus::mesh::shell::{ShellSpec, hemi_ellipsoid_shell};
use sulcus::render::gpu::GpuRenderer;
use sulcus::render::{Image, Picture, RenderField, Renderer, View, frame, scene};

fn hemisphere_surface() -> sulcus::render::Surface {
    let mesh = hemi_ellipsoid_shell(&ShellSpec {
        outer_radius: 20.0,
        inner_radius: 10.0,
        axes: [1.0, 0.75, 1.0],
        cortex_fraction: 0.1,
        n: 8,
        cortex_layers: 1,
        subcortex_layers: 1,
        grading: 1.0,
    });
    // A displacement with a visible pattern: u = 0.05 X₃ e₁.
    let u: Vec<f64> = mesh
        .nodes
        .iter()
        .flat_map(|x| [0.05 * x.z, 0.0, 0.0])
        .collect();
    scene::outer_surface(&mesh, &u, None, RenderField::NormalDisplacement)
        .unwrap()
        .0
}

fn picture(view: View, surface: &sulcus::render::Surface) -> Picture {
    Picture {
        view,
        size: 200,
        range: scene::range(&surface.values, true),
        signed: true,
        title: "test".into(),
        label: "u·N".into(),
    }
}

fn is_background(image: &Image, x: u32, y: u32) -> bool {
    let k = 3 * (y * image.width + x) as usize;
    image.rgb[k..k + 3] == [255, 255, 255]
}

/// The object covers a good part of the plot area and leaves its border white.
fn assert_framed(image: &Image, what: &str) {
    let area = frame::plot_area(image.width);
    let (x0, y0) = (area.x.floor() as u32, area.y.floor() as u32);
    let (x1, y1) = (
        (area.x + area.width).ceil() as u32 - 1,
        (area.y + area.height).ceil() as u32 - 1,
    );
    let mut covered = 0;
    for y in y0..=y1 {
        for x in x0..=x1 {
            let border = x == x0 || x == x1 || y == y0 || y == y1;
            let background = is_background(image, x, y);
            assert!(
                !border || background,
                "{what}: the object touches the frame at ({x}, {y})"
            );
            covered += usize::from(!background);
        }
    }
    let fraction = covered as f64 / ((x1 - x0 + 1) * (y1 - y0 + 1)) as f64;
    assert!(
        fraction > 0.2,
        "{what}: the object covers only {fraction:.3} of the plot area"
    );
}

#[test]
fn cpu_renders_are_framed_non_empty_and_repeat_exactly() {
    let surface = hemisphere_surface();
    for view in View::ALL {
        let p = picture(view, &surface);
        let a = Renderer::Cpu.draw(&surface, &p);
        assert_framed(&a, view.name());
        let b = Renderer::Cpu.draw(&surface, &p);
        assert!(a == b, "{}: two renders differ", view.name());
    }
}

#[test]
fn gpu_renders_repeat_exactly_and_match_the_cpu_rasteriser() {
    // Skipped with a line where no adapter opens, a failure under SULCUS_REQUIRE_GPU=1 (CI).
    let gpu = match GpuRenderer::open() {
        Ok(g) => g,
        Err(e) if std::env::var("SULCUS_REQUIRE_GPU").as_deref() == Ok("1") => {
            panic!("SULCUS_REQUIRE_GPU=1 but no adapter opens: {e}")
        }
        Err(e) => {
            eprintln!("skipped, no GPU adapter: {e}");
            return;
        }
    };
    let gpu = Renderer::Gpu(gpu);
    let surface = hemisphere_surface();
    for view in View::ALL {
        let p = picture(view, &surface);
        let a = gpu.draw(&surface, &p);
        assert_framed(&a, view.name());
        assert!(
            a == gpu.draw(&surface, &p),
            "{}: two renders differ",
            view.name()
        );
        // Same camera, light and colours; the rasterisers differ only at edges and by
        // rounding.
        let cpu = Renderer::Cpu.draw(&surface, &p);
        let far = a
            .rgb
            .chunks(3)
            .zip(cpu.rgb.chunks(3))
            .filter(|(g, c)| g.iter().zip(c.iter()).any(|(g, c)| g.abs_diff(*c) > 24))
            .count();
        let fraction = far as f64 / (a.width * a.height) as f64;
        assert!(
            fraction < 0.02,
            "{}: {fraction:.4} of the pixels differ",
            view.name()
        );
    }
}

#[test]
fn the_render_shader_validates() {
    let module = naga::front::wgsl::parse_str(sulcus::render::gpu::SHADER).unwrap();
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::empty(),
    )
    .validate(&module)
    .unwrap();
}
