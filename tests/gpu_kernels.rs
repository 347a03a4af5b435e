//! The WGSL kernels against their Rust twins: every mechanics kernel and every specialisation
//! on random states (relative difference ≤ 1e-12 in f64), the tangent product against central
//! differences of the GPU residual, the f64 ln helper against Rust's ln, naga validation of
//! every shader variant, and bit-identical repeats.

mod common;

use common::{Lcg, gpu_or_skip, relative_error, shell_problem, small_shell};
use sulcus::backend::Backend;
use sulcus::backend::cpu::CpuBackend;
use sulcus::backend::gpu::GpuBackend;
use sulcus::backend::gpu::shaders::{self, MECHANICS_ENTRY_POINTS, MechanicsVariant};
use sulcus::backend::transport::Transport;
use sulcus::fem::hex::QPS;
use sulcus::linalg::chebyshev::ChebyshevPolynomial;
use sulcus::mesh::Region;
use sulcus::physics::mechanics::StressForm;
use sulcus::solve::matrix_free::tangent_diagonal;

fn relative_difference(a: &[f64], b: &[f64]) -> f64 {
    let diff = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    let scale = b.iter().map(|y| y.abs()).fold(0.0, f64::max);
    diff / scale
}

/// Parses and validates a module (f64 on), then specialises and translates it to SPIR-V for
/// each (entry point, constants) pair.
fn check_module(source: &str, pipelines: &[(&str, Vec<(&str, f64)>)]) {
    let module = naga::front::wgsl::parse_str(source).unwrap_or_else(|e| {
        panic!("{}", e.emit_to_string(source));
    });
    let mut validator = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::default() | naga::valid::Capabilities::FLOAT64,
    );
    let info = validator
        .validate(&module)
        .unwrap_or_else(|e| panic!("{}", e.emit_to_string(source)));
    for (entry, constants) in pipelines {
        let constants: naga::back::PipelineConstants =
            constants.iter().map(|(k, v)| (k.to_string(), *v)).collect();
        let (specialised, specialised_info) = naga::back::pipeline_constants::process_overrides(
            &module,
            &info,
            Some((naga::ShaderStage::Compute, entry)),
            &constants,
        )
        .unwrap_or_else(|e| panic!("{entry} {constants:?}: {e}"));
        let pipeline = naga::back::spv::PipelineOptions {
            shader_stage: naga::ShaderStage::Compute,
            entry_point: entry.to_string(),
        };
        let words = naga::back::spv::write_vec(
            &specialised,
            &specialised_info,
            &naga::back::spv::Options::default(),
            Some(&pipeline),
        )
        .unwrap_or_else(|e| panic!("{entry} {constants:?}: SPIR-V: {e}"));
        assert!(words.len() > 100, "{entry}: {} words", words.len());
    }
}

#[test]
fn every_shader_variant_parses_validates_and_translates() {
    let mechanics: Vec<(&str, Vec<(&str, f64)>)> = MechanicsVariant::all()
        .iter()
        .flat_map(|v| {
            MECHANICS_ENTRY_POINTS
                .iter()
                .chain([&shaders::GALERKIN_ENTRY_POINT])
                .map(|&e| (e, v.constants().to_vec()))
                .collect::<Vec<_>>()
        })
        .collect();
    check_module(&shaders::mechanics_source(), &mechanics);
    // The preconditioner's products in f32: the tangent product of every variant.
    let rounded: Vec<(&str, Vec<(&str, f64)>)> = MechanicsVariant::all()
        .iter()
        .map(|v| (MECHANICS_ENTRY_POINTS[1], v.constants().to_vec()))
        .collect();
    check_module(&shaders::mechanics_source_f32(), &rounded);
    check_module(
        shaders::PRECISION,
        &[("round_to_f32", vec![]), ("widen_to_f64", vec![])],
    );
    use shaders::{TransportOperation, TransportVariant};
    let mut transport: Vec<(&str, Vec<(&str, f64)>)> = TransportVariant::all()
        .iter()
        .flat_map(|v| {
            TransportOperation::ALL.map(|op| ("transport_element", v.constants(op).to_vec()))
        })
        .collect();
    assert_eq!(transport.len(), 80);
    transport.push(("kept_product", vec![]));
    check_module(&shaders::transport_source(), &transport);
    check_module(
        shaders::TRANSFER,
        &[("prolong_add", vec![]), ("restrict_residual", vec![])],
    );
    check_module(shaders::ELEMENT_MATRIX, &[("frozen_product", vec![])]);
    check_module(
        shaders::NODAL_INVERSE,
        &[("add_to_blocks", vec![]), ("invert_blocks", vec![])],
    );
}

#[test]
fn the_device_nodal_inverse_matches_the_rust_reference() {
    use sulcus::backend::gpu::nodal_inverse::{NodalInverseKernel, block_additions};
    use sulcus::backend::gpu::space::DeviceSpace;
    use sulcus::linalg::jacobi::nodal_block_inverse;
    let Some(gpu) = gpu_or_skip("the_device_nodal_inverse_matches_the_rust_reference") else {
        return;
    };
    let nodes = 700;
    let n = 3 * nodes;
    let mut rng = Lcg(5);
    // Diagonally dominant blocks, nonsymmetric, of both signs.
    let mut blocks: Vec<f64> = (0..9 * nodes).map(|_| rng.next()).collect();
    for node in 0..nodes {
        let sign = if node % 5 == 0 { -1.0 } else { 1.0 };
        for c in 0..3 {
            blocks[9 * node + 4 * c] += sign * 4.0;
        }
    }
    // Prescribed or held: every seventh dof, and every eleventh node whole.
    let mask: Vec<f64> = (0..n)
        .map(|d| f64::from(d % 7 != 3 && (d / 3) % 11 != 2))
        .collect();
    let shift: Vec<f64> = (0..n).map(|d| mask[d] * (1.0 + rng.next())).collect();
    // Entries within blocks (twice at some, summed) and between nodes (not in any block).
    let entries: Vec<(u32, u32, f64)> = (0..400u32)
        .map(|k| {
            let node = (37 * k) % nodes as u32;
            let (r, c) = (3 * node + k % 3, 3 * node + (k / 3) % 3);
            let c = if k % 4 == 0 { (c + 3) % n as u32 } else { c };
            (r, c, rng.next())
        })
        .collect();
    let additions = block_additions(&entries);
    assert!(additions.len() < entries.len(), "some slots repeat");
    let mut with_entries = blocks.clone();
    for &(r, c, v) in &entries {
        if r / 3 == c / 3 {
            with_entries[9 * (r as usize / 3) + 3 * (c as usize % 3) + r as usize % 3] += v;
        }
    }
    let kernel = NodalInverseKernel::new(&gpu);
    let vectors = DeviceSpace::new(&gpu, n, 9 * nodes).expect("fits");
    gpu.queue
        .write_buffer(&vectors.shift, 0, bytemuck::cast_slice(&shift));
    gpu.queue
        .write_buffer(&vectors.mask, 0, bytemuck::cast_slice(&mask));
    for block in [true, false] {
        let blocks_buffer = gpu.storage("test blocks", &blocks, true).expect("fits");
        kernel
            .invert(
                &gpu,
                &blocks_buffer,
                &additions,
                (n, &vectors.mask, &vectors.shift, &vectors.inverse),
                block,
            )
            .expect("fits");
        let readback = gpu.readback("test readback", (8 * 9 * nodes) as u64);
        let mut encoder = gpu.device.create_command_encoder(&Default::default());
        encoder.copy_buffer_to_buffer(&vectors.inverse, 0, &readback, 0, (8 * 9 * nodes) as u64);
        gpu.queue.submit([encoder.finish()]);
        let mut got = vec![0.0; 9 * nodes];
        gpu.read(&readback, &mut got);
        let expected: Vec<f64> = (0..nodes)
            .flat_map(|node| {
                let moves = std::array::from_fn(|c| mask[3 * node + c] == 1.0);
                let shift = std::array::from_fn(|c| shift[3 * node + c]);
                nodal_block_inverse(&with_entries[9 * node..9 * node + 9], moves, shift, block)
            })
            .collect();
        let e = relative_difference(&got, &expected);
        println!("block {block}: {e:.1e}");
        assert!(e <= 1e-13, "block {block}: {e:.1e}");
        // Exactly zero in the rows and columns that stay.
        for (k, &g) in got.iter().enumerate() {
            let (node, j, i) = (k / 9, (k % 9) / 3, k % 3);
            if mask[3 * node + i] == 0.0 || mask[3 * node + j] == 0.0 || !block && i != j {
                assert_eq!(g, 0.0, "node {node} ({i}, {j})");
            }
        }
    }
}

#[test]
fn device_element_matrices_match_the_cpu_frozen_tangent() {
    use sulcus::backend::gpu::element_matrix::DeviceElementMatrices;
    use sulcus::fem::element_matrix::ELEMENT_MATRIX;
    let Some(gpu) = gpu_or_skip("element matrices") else {
        return;
    };
    let spec = small_shell(4, 2, 2, [1.0, 0.75, 1.0]);
    let mut cpu = CpuBackend::new(shell_problem(&spec, StressForm::Consistent));
    let p = shell_problem(&spec, StressForm::Consistent);
    let mut rng = Lcg(11);
    let k: Vec<f64> = (0..ELEMENT_MATRIX * p.mesh.n_elements())
        .map(|_| rng.next())
        .collect();
    // The device holds the symmetric part of each matrix.
    let mut symmetric = k.clone();
    for (s, k) in symmetric
        .chunks_exact_mut(24 * 24)
        .zip(k.chunks_exact(24 * 24))
    {
        for r in 0..24 {
            for c in 0..24 {
                s[24 * r + c] = 0.5 * (k[24 * r + c] + k[24 * c + r]);
            }
        }
    }
    let v: Vec<f64> = (0..p.dofs.n_free()).map(|_| rng.next()).collect();
    cpu.freeze_tangent(Some(symmetric));
    let mut expected = vec![0.0; v.len()];
    cpu.apply_tangent(&vec![0.0; v.len()], &v, &mut expected)
        .unwrap();
    let mut device = DeviceElementMatrices::new(&gpu, &p.mesh, &p.colours).unwrap();
    device.set_matrices(&k);
    let mut v_full = vec![0.0; p.dofs.n_dofs()];
    p.dofs.expand(&v, &mut v_full);
    let mut y_full = vec![0.0; v_full.len()];
    device.apply(&v_full, &mut y_full);
    let mut got = vec![0.0; v.len()];
    p.dofs.restrict(&y_full, &mut got);
    let d = relative_difference(&got, &expected);
    eprintln!("element matrices: device against CPU {d:.1e}");
    assert!(d <= 1e-12, "{d:e}");
    let mut again = vec![0.0; y_full.len()];
    device.apply(&v_full, &mut again);
    assert!(
        again
            .iter()
            .zip(&y_full)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );
}

/// A random strained, grown state on a small hemi-ellipsoid: displacements up to 0.1 mm,
/// g ∈ [1, 1.5] in the cortex.
fn random_state(cpu: &CpuBackend, seed: u64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let p = cpu.problem();
    let mut rng = Lcg(seed);
    let u: Vec<f64> = (0..p.dofs.n_free()).map(|_| 0.1 * rng.next()).collect();
    let v: Vec<f64> = (0..p.dofs.n_free()).map(|_| rng.next()).collect();
    let mut g = vec![1.0; p.n_qps()];
    for (e, region) in p.mesh.regions.iter().enumerate() {
        if *region == Region::Cortex {
            for q in 0..QPS {
                g[QPS * e + q] = 1.25 + 0.25 * rng.next();
            }
        }
    }
    (u, v, g)
}

#[test]
fn mechanics_kernels_match_the_rust_reference_for_every_variant() {
    let Some(gpu) = gpu_or_skip("mechanics kernels") else {
        return;
    };
    let spec = small_shell(4, 2, 2, [1.0, 0.75, 1.0]);
    for variant in MechanicsVariant::all() {
        let problem = || {
            let mut p = shell_problem(&spec, variant.form);
            p.element = variant.element;
            p
        };
        let mut cpu = CpuBackend::new(problem());
        let mut gpu = GpuBackend::with_variant(gpu.clone(), problem(), variant).unwrap();
        let (u, v, mut g) = random_state(&cpu, 11);
        if !variant.growth {
            g.fill(1.0);
        }
        cpu.set_growth_stretch(&g);
        gpu.set_growth_stretch(&g);
        let n = u.len();
        let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);

        cpu.residual(&u, &mut a).unwrap();
        gpu.residual(&u, &mut b).unwrap();
        let residual = relative_difference(&b, &a);

        cpu.apply_tangent(&u, &v, &mut a).unwrap();
        gpu.apply_tangent(&u, &v, &mut b).unwrap();
        let product = relative_difference(&b, &a);

        tangent_diagonal(&mut cpu, &u, &mut a).unwrap();
        tangent_diagonal(&mut gpu, &u, &mut b).unwrap();
        let diagonal = relative_difference(&b, &a);

        let (ec, eg) = (cpu.energy(&u).unwrap(), gpu.energy(&u).unwrap());
        let energy = (eg - ec).abs() / ec.abs();
        eprintln!(
            "{variant:?}: residual {residual:.2e}, J·v {product:.2e}, diagonal {diagonal:.2e}, energy {energy:.2e}"
        );
        for (what, d) in [
            ("residual", residual),
            ("J·v", product),
            ("diagonal", diagonal),
            ("energy", energy),
        ] {
            assert!(d <= 1e-12, "{variant:?} {what}: relative difference {d:e}");
        }
    }
}

/// The preconditioner's product in f32 (`backend::gpu::rounded`) is K v to within f32's
/// rounding, for every variant: neither the f64 product (closer than 1e-12) nor far from it;
/// the same bits on every call; and K v again from the f64 product after it.
#[test]
fn the_f32_preconditioner_product_is_k_v_rounded() {
    let Some(gpu) = gpu_or_skip("the f32 tangent product") else {
        return;
    };
    let spec = small_shell(4, 2, 2, [1.0, 0.75, 1.0]);
    for variant in MechanicsVariant::all() {
        let mut problem = shell_problem(&spec, variant.form);
        problem.element = variant.element;
        let cpu = CpuBackend::new(shell_problem(&spec, variant.form));
        let mut device = GpuBackend::with_variant(gpu.clone(), problem, variant).unwrap();
        device.set_rounded_smoothing(true).unwrap();
        let (u, v, mut g) = random_state(&cpu, 13);
        if !variant.growth {
            g.fill(1.0);
        }
        device.set_growth_stretch(&g);
        let n = u.len();
        let (mut exact, mut rounded, mut again) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        device.apply_tangent(&u, &v, &mut exact).unwrap();
        device
            .apply_preconditioner_tangent(&u, &v, &mut rounded)
            .unwrap();
        device
            .apply_preconditioner_tangent(&u, &v, &mut again)
            .unwrap();
        let d = relative_difference(&rounded, &exact);
        eprintln!("{variant:?}: f32 product against K v {d:.2e}");
        assert!((1e-12..=1e-5).contains(&d), "{variant:?}: {d:e}");
        assert_eq!(rounded, again, "{variant:?}: deterministic");
        device.apply_tangent(&u, &v, &mut again).unwrap();
        assert_eq!(
            again, exact,
            "{variant:?}: the f64 product after the f32 one"
        );
        device.set_rounded_smoothing(false).unwrap();
        device
            .apply_preconditioner_tangent(&u, &v, &mut again)
            .unwrap();
        assert_eq!(again, exact, "{variant:?}: in f64 where told so");
    }
}

#[test]
fn gpu_tangent_product_matches_central_differences_of_the_gpu_residual() {
    let Some(gpu) = gpu_or_skip("tangent product against differences") else {
        return;
    };
    let spec = small_shell(4, 2, 2, [1.0, 0.75, 1.0]);
    for variant in MechanicsVariant::all().into_iter().filter(|v| v.growth) {
        let form = variant.form;
        let cpu = CpuBackend::new(shell_problem(&spec, form));
        let (u, v, g) = random_state(&cpu, 5);
        let mut problem = shell_problem(&spec, form);
        problem.element = variant.element;
        let mut gpu = GpuBackend::with_variant(gpu.clone(), problem, variant).unwrap();
        gpu.set_growth_stretch(&g);
        let n = u.len();
        let mut jv = vec![0.0; n];
        gpu.apply_tangent(&u, &v, &mut jv).unwrap();
        let h = 1e-6;
        let shifted = |s: f64| u.iter().zip(&v).map(|(a, b)| a + s * b).collect::<Vec<_>>();
        let (mut rp, mut rm) = (vec![0.0; n], vec![0.0; n]);
        gpu.residual(&shifted(h), &mut rp).unwrap();
        gpu.residual(&shifted(-h), &mut rm).unwrap();
        let fd: Vec<f64> = rp
            .iter()
            .zip(&rm)
            .map(|(p, m)| (p - m) / (2.0 * h))
            .collect();
        let d = relative_difference(&jv, &fd);
        eprintln!("{variant:?}: |J·v − FD| / |FD| = {d:.2e}");
        assert!(d < 1e-6, "{variant:?}: {d:e}");
    }
}

#[test]
fn gpu_results_repeat_bit_for_bit() {
    let Some(gpu) = gpu_or_skip("determinism") else {
        return;
    };
    let spec = small_shell(4, 2, 2, [1.0, 0.75, 1.0]);
    let cpu = CpuBackend::new(shell_problem(&spec, StressForm::Consistent));
    let (u, v, g) = random_state(&cpu, 3);
    let mut gpu = GpuBackend::new_on(gpu, shell_problem(&spec, StressForm::Consistent)).unwrap();
    gpu.set_growth_stretch(&g);
    let n = u.len();
    let run = |gpu: &mut GpuBackend| {
        let (mut r, mut y) = (vec![0.0; n], vec![0.0; n]);
        gpu.residual(&u, &mut r).unwrap();
        gpu.apply_tangent(&u, &v, &mut y).unwrap();
        (r, y, gpu.energy(&u).unwrap())
    };
    let first = run(&mut gpu);
    let second = run(&mut gpu);
    assert!(
        first
            .0
            .iter()
            .zip(&second.0)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );
    assert!(
        first
            .1
            .iter()
            .zip(&second.1)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );
    assert_eq!(first.2.to_bits(), second.2.to_bits());
}

/// Runs `ln_1p` of shaders/log.wgsl on the device over `x`.
fn gpu_ln_1p(gpu: &sulcus::backend::gpu::Gpu, x: &[f64]) -> Vec<f64> {
    use wgpu::util::DeviceExt;
    let source = format!(
        "{}\n@group(0) @binding(0) var<storage, read_write> data: array<f64>;\n\
         @compute @workgroup_size(64) fn main(@builtin(global_invocation_id) id: vec3<u32>) {{\n\
         if id.x < arrayLength(&data) {{ data[id.x] = ln_1p(data[id.x]); }} }}",
        shaders::LOG
    );
    let device = &gpu.device;
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: None,
        source: wgpu::ShaderSource::Wgsl(source.into()),
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: None,
        layout: None,
        module: &module,
        entry_point: Some("main"),
        compilation_options: Default::default(),
        cache: None,
    });
    let data = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: None,
        contents: bytemuck::cast_slice(x),
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
    });
    let bytes = std::mem::size_of_val(x) as u64;
    let readback = gpu.readback("ln readback", bytes);
    let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[wgpu::BindGroupEntry {
            binding: 0,
            resource: data.as_entire_binding(),
        }],
    });
    let mut encoder = device.create_command_encoder(&Default::default());
    {
        let mut pass = encoder.begin_compute_pass(&Default::default());
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &group, &[]);
        pass.dispatch_workgroups((x.len() as u32).div_ceil(64), 1, 1);
    }
    encoder.copy_buffer_to_buffer(&data, 0, &readback, 0, bytes);
    gpu.queue.submit([encoder.finish()]);
    let mut out = vec![0.0; x.len()];
    gpu.read(&readback, &mut out);
    out
}

#[test]
fn wgsl_ln_matches_rust_ln_over_six_decades() {
    let Some(gpu) = gpu_or_skip("f64 ln") else {
        return;
    };
    // 1 + x log-spaced over (1e-3, 1e3), and |x| down to 1e-12 where ln(1 + x) ≈ x.
    let mut y: Vec<f64> = (0..=60_000)
        .map(|i| 10f64.powf(-3.0 + 6.0 * i as f64 / 60_000.0))
        .collect();
    y.retain(|&y| y > 1e-3 && y < 1e3);
    let mut x: Vec<f64> = y.iter().map(|y| y - 1.0).collect();
    x.extend((0..200).flat_map(|k| {
        let s = 10f64.powf(-12.0 + 10.0 * k as f64 / 200.0);
        [s, -s]
    }));
    let got = gpu_ln_1p(&gpu, &x);
    let worst = x
        .iter()
        .zip(&got)
        .map(|(x, g)| (g - x.ln_1p()).abs() / x.ln_1p().abs())
        .fold(0.0, f64::max);
    eprintln!("worst relative difference of WGSL ln_1p against Rust: {worst:.2e}");
    assert!(worst <= 1e-14, "{worst:e}");
    // f64::max passes over NaN, so finiteness is checked apart.
    assert!(got.iter().all(|v| v.is_finite()));
}

/// A transport problem on a small hemi-ellipsoid with the terms of `variant`: D = 0.1, a radial
/// velocity field with speed 0.1, R = 0.1.
fn transport_problem(
    variant: &shaders::TransportVariant,
) -> sulcus::backend::transport::TransportProblem {
    use glam::DVec3;
    use std::sync::Arc;
    use sulcus::fem::dofs::DofMap;
    use sulcus::fem::geometry::ReferenceGeometry;
    use sulcus::physics::transport::{AdvectionForm, TransportCoefficients};
    let mesh = sulcus::mesh::shell::hemi_ellipsoid_shell(&small_shell(4, 2, 2, [1.0, 0.75, 1.0]));
    let geometry = Arc::new(ReferenceGeometry::new(&mesh).unwrap());
    let dofs = DofMap::concentration(&mesh, 1.0);
    let velocity = (mesh.nodes.iter())
        .map(|x| {
            if variant.advection {
                x.normalize() * 0.1
            } else {
                DVec3::ZERO
            }
        })
        .collect();
    let reaction = vec![if variant.reaction { 0.1 } else { 0.0 }; mesh.n_nodes()];
    let coefficients = TransportCoefficients {
        diffusivity: if variant.diffusion { 0.1 } else { 0.0 },
        form: if variant.conservative {
            AdvectionForm::Conservative
        } else {
            AdvectionForm::Paper
        },
        supg: variant.supg,
    };
    sulcus::backend::transport::TransportProblem::new(
        Arc::new(mesh),
        geometry,
        dofs,
        coefficients,
        velocity,
        reaction,
    )
}

/// A x − b, A x and diag A at every node from the Rust reference (`TransportProblem::points`,
/// `transport_point`), element by element.
fn transport_reference(
    p: &sulcus::backend::transport::TransportProblem,
    u: &[f64],
    c_old: &[f64],
    x: &[f64],
    dt: f64,
) -> [Vec<f64>; 3] {
    use sulcus::physics::transport::transport_point;
    let n = p.mesh.n_nodes();
    let (mut residual, mut product, mut diagonal) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    for (e, nodes) in p.mesh.elements.iter().enumerate() {
        let (mut a, mut b) = ([[0.0; 8]; 8], [0.0; 8]);
        for point in &p.points(e, Some(u)).unwrap() {
            let at = |f: &[f64]| -> f64 { (0..8).map(|k| f[nodes[k] as usize] * point.n[k]).sum() };
            let (c_q, r_q) = (at(c_old), at(&p.reaction));
            transport_point(&p.coefficients, point, dt, c_q, r_q, &mut a, &mut b);
        }
        for i in 0..8 {
            let ax: f64 = (0..8).map(|j| a[i][j] * x[nodes[j] as usize]).sum();
            let node = nodes[i] as usize;
            residual[node] += ax - b[i];
            product[node] += ax;
            diagonal[node] += a[i][i];
        }
    }
    [residual, product, diagonal]
}

/// Both forms of the products: the element matrices kept for the step, and matrix-free.
fn both_transports(
    gpu: &sulcus::backend::gpu::Gpu,
    variant: &sulcus::backend::gpu::shaders::TransportVariant,
) -> [sulcus::backend::gpu::transport::GpuTransport; 2] {
    use sulcus::backend::gpu::transport::GpuTransport;
    let kept = GpuTransport::new(gpu.clone(), transport_problem(variant)).unwrap();
    let free = GpuTransport::matrix_free(gpu.clone(), transport_problem(variant)).unwrap();
    assert!(kept.keeps_matrices() && !free.keeps_matrices());
    [kept, free]
}

#[test]
fn transport_matrices_beyond_one_binding_leave_the_products_matrix_free() {
    use sulcus::backend::gpu::shaders::TransportVariant;
    use sulcus::backend::gpu::transport::GpuTransport;
    let Some(gpu) = gpu_or_skip("transport matrices beyond the binding limit") else {
        return;
    };
    let variant = TransportVariant::all().pop().unwrap();
    let problem = transport_problem(&variant);
    // 64 f64 per element: a device whose binding holds every other array but not those, as
    // lavapipe's 128 MiB cannot beyond 262,144 elements.
    let matrices = 8 * 64 * problem.mesh.n_elements() as u64;
    let mut small = gpu.clone();
    small.limits.max_storage_buffer_binding_size = matrices - 8;
    let n = problem.mesh.n_nodes();
    let mut fallback = GpuTransport::new(small, problem).unwrap();
    assert!(!fallback.keeps_matrices());
    let [mut kept, _] = both_transports(&gpu, &variant);
    let mut rng = Lcg(29);
    let u: Vec<f64> = (0..3 * n).map(|_| 0.05 * rng.next()).collect();
    let c_old: Vec<f64> = (0..n).map(|_| 0.5 + 0.1 * rng.next()).collect();
    let a = kept.step(Some(&u), &c_old, 1.0).unwrap();
    let b = fallback.step(Some(&u), &c_old, 1.0).unwrap();
    let d = relative_difference(&b, &a);
    assert!(d <= 1e-10, "matrix-free against kept: {d:e}");
}

#[test]
fn transport_kernels_match_the_rust_reference_for_every_variant() {
    use sulcus::backend::gpu::shaders::{TransportOperation, TransportVariant};
    use sulcus::backend::gpu::transport::GpuTransport;
    let Some(gpu) = gpu_or_skip("transport kernels") else {
        return;
    };
    let mut worst: f64 = 0.0;
    for variant in TransportVariant::all() {
        let problem = transport_problem(&variant);
        assert_eq!(GpuTransport::variant(&problem), variant);
        let n = problem.mesh.n_nodes();
        let mut rng = Lcg(17);
        let mut state = || {
            let u: Vec<f64> = (0..3 * n).map(|_| 0.1 * rng.next()).collect();
            let c_old: Vec<f64> = (0..n).map(|_| 0.75 + 0.25 * rng.next()).collect();
            let x: Vec<f64> = (0..n).map(|_| 0.75 + 0.25 * rng.next()).collect();
            (u, c_old, x)
        };
        // Two states and steps one after the other: the kept matrices follow the second.
        let steps = [(state(), 0.5), (state(), 2.0)];
        for mut transport in both_transports(&gpu, &variant) {
            for ((u, c_old, x), dt) in &steps {
                let reference = transport_reference(&problem, u, c_old, x, *dt);
                for (k, op) in [
                    TransportOperation::Residual,
                    TransportOperation::Product,
                    TransportOperation::Diagonal,
                ]
                .into_iter()
                .enumerate()
                {
                    let got = transport.evaluate(op, Some(u), c_old, x, *dt).unwrap();
                    let d = relative_difference(&got, &reference[k]);
                    worst = worst.max(d);
                    let kept = transport.keeps_matrices();
                    assert!(
                        d <= 1e-12,
                        "{variant:?} {op:?} (kept: {kept}), Δt = {dt}: relative difference {d:e}"
                    );
                }
            }
        }
    }
    eprintln!(
        "transport kernels, 20 variants × 3 operations × kept or not: worst relative difference {worst:.2e}"
    );
}

#[test]
fn a_gpu_transport_step_matches_the_cpu_lu_step() {
    use sulcus::backend::cpu::transport::CpuTransport;
    use sulcus::backend::gpu::shaders::TransportVariant;
    let Some(gpu) = gpu_or_skip("transport step") else {
        return;
    };
    let variant = TransportVariant {
        diffusion: true,
        advection: true,
        reaction: true,
        supg: true,
        conservative: false,
    };
    let n = transport_problem(&variant).mesh.n_nodes();
    let mut rng = Lcg(23);
    let u: Vec<f64> = (0..3 * n).map(|_| 0.05 * rng.next()).collect();
    let c_old: Vec<f64> = (0..n).map(|_| 0.5 + 0.1 * rng.next()).collect();
    let mut cpu = CpuTransport::new(transport_problem(&variant));
    let [mut kept, mut free] = both_transports(&gpu, &variant);
    for dt in [0.5, 2.0] {
        let a = cpu.step(Some(&u), &c_old, dt).unwrap();
        let b = kept.step(Some(&u), &c_old, dt).unwrap();
        let c = free.step(Some(&u), &c_old, dt).unwrap();
        let (d, d_free) = (relative_difference(&b, &a), relative_difference(&c, &a));
        eprintln!(
            "Δt = {dt}: GPU GMRES against CPU LU {d:.2e} (matrices kept), {d_free:.2e} (matrix-free)"
        );
        assert!(
            d <= 1e-10 && d_free <= 1e-10,
            "Δt = {dt}: {d:e}, {d_free:e}"
        );
    }
    assert!(kept.krylov_iterations() > 0 && free.krylov_iterations() > 0);
    eprintln!(
        "GMRES iterations: {} (matrices kept), {} (matrix-free)",
        kept.krylov_iterations(),
        free.krylov_iterations()
    );
}

#[test]
fn the_device_dot_product_matches_a_rust_sum_and_repeats_bit_for_bit() {
    use sulcus::backend::gpu::space::DeviceSpace;
    use sulcus::linalg::VectorSpace;
    let Some(gpu) = gpu_or_skip("device dot product") else {
        return;
    };
    // More entries than one pass of the reduction covers (1024 groups of 256).
    let n = 300_007;
    let mut rng = Lcg(41);
    let a: Vec<f64> = (0..n).map(|_| rng.next()).collect();
    let c: Vec<f64> = (0..n).map(|_| rng.next()).collect();
    let mut space = DeviceSpace::new(&gpu, n, n).expect("fits");
    let (a_buf, c_buf) = (space.zeros(), space.zeros());
    space.upload(&a_buf, &a);
    space.upload(&c_buf, &c);
    let mut dot = |x: &wgpu::Buffer, y: &wgpu::Buffer| space.dot(x, y);
    let device = dot(&a_buf, &c_buf);
    let host: f64 = a.iter().zip(&c).map(|(x, y)| x * y).sum();
    let scale: f64 = a.iter().zip(&c).map(|(x, y)| (x * y).abs()).sum();
    eprintln!(
        "dot: device {device:e}, host {host:e}, difference / Σ|aᵢcᵢ| {:.2e}",
        (device - host).abs() / scale
    );
    assert!((device - host).abs() <= 1e-14 * scale);
    assert_eq!(dot(&a_buf, &c_buf).to_bits(), device.to_bits());
    let norm2 = dot(&a_buf, &a_buf);
    let host2: f64 = a.iter().map(|x| x * x).sum();
    assert!((norm2 - host2).abs() <= 1e-14 * host2);
}

#[test]
fn device_gmres_matches_host_gmres_on_the_paper_tangent() {
    use sulcus::solve::linear::LinearSolver;
    let Some(gpu) = gpu_or_skip("device GMRES") else {
        return;
    };
    let spec = small_shell(4, 2, 2, [1.0, 0.75, 1.0]);
    let mut cpu = CpuBackend::new(shell_problem(&spec, StressForm::Paper));
    let mut gpu = GpuBackend::new_on(gpu, shell_problem(&spec, StressForm::Paper)).unwrap();
    // A strained state without growth: the operator GMRES sees is well conditioned, so the
    // test is about the device recurrence (restarts included), not about a hard system.
    let (u, v, _) = random_state(&cpu, 13);
    let u: Vec<f64> = u.iter().map(|x| 0.1 * x).collect();
    let n = u.len();
    let (mut x_cpu, mut x_gpu) = (vec![0.0; n], vec![0.0; n]);
    let mut host = LinearSolver::matrix_free(cpu.problem());
    let mut device = LinearSolver::matrix_free(gpu.problem());
    let a = host.solve(&mut cpu, &u, &v, &mut x_cpu, 1e-10).unwrap();
    let b = device.solve(&mut gpu, &u, &v, &mut x_gpu, 1e-10).unwrap();
    let d = relative_difference(&x_gpu, &x_cpu);
    eprintln!(
        "GMRES: host {} iterations, device {}, solutions {d:.2e} apart",
        a.iterations, b.iterations
    );
    // Restarts (60) are passed, so the restarted path is exercised.
    assert!(b.iterations > 60, "{b:?}");
    assert!(a.iterations.abs_diff(b.iterations) <= 3, "{a:?} {b:?}");
    assert!(d <= 1e-8, "{d:e}");
    let mut again = vec![0.0; n];
    device.solve(&mut gpu, &u, &v, &mut again, 1e-10).unwrap();
    assert!(
        again
            .iter()
            .zip(&x_gpu)
            .all(|(p, q)| p.to_bits() == q.to_bits())
    );
}

#[test]
fn device_cg_matches_host_cg_on_the_same_tangent() {
    use sulcus::backend::DeviceSolve;
    use sulcus::linalg::KrylovMethod;
    use sulcus::solve::linear::LinearSolver;
    use sulcus::solve::matrix_free::Preconditioner;
    let Some(gpu) = gpu_or_skip("device CG") else {
        return;
    };
    let spec = small_shell(6, 2, 2, [1.0, 0.75, 1.0]);
    let mut cpu = CpuBackend::new(shell_problem(&spec, StressForm::Consistent));
    let mut gpu = GpuBackend::new_on(gpu, shell_problem(&spec, StressForm::Consistent)).unwrap();
    let (u, v, _) = random_state(&cpu, 9);
    // A mildly grown state that keeps the tangent positive definite.
    let g = cpu.problem().uniform_cortex_stretch(1.02);
    let u: Vec<f64> = u.iter().map(|x| 0.1 * x).collect();
    cpu.set_growth_stretch(&g);
    gpu.set_growth_stretch(&g);
    let n = u.len();
    // Chebyshev runs on the device for CG (not a host fallback).
    let request = DeviceSolve {
        method: KrylovMethod::Cg,
        u: &u,
        shift: None,
        b: &v,
        rtol: 1e-2,
        max_iterations: 5,
        block_jacobi: true,
        chebyshev: Some((
            ChebyshevPolynomial::for_material(&cpu.problem().material),
            2.0,
        )),
        multigrid: None,
        extra: None,
        mask: None,
    };
    assert!(gpu.device_krylov(&request, &mut vec![0.0; n]).is_some());
    // The material's polynomial (degree 10 here), then one of another degree on the same
    // device backend, whose CG vectors are made again for it.
    for (preconditioner, polynomial) in [
        (Preconditioner::BlockJacobi, None),
        (Preconditioner::Chebyshev, None),
        (
            Preconditioner::Chebyshev,
            Some(ChebyshevPolynomial::with_range(30.0)),
        ),
    ] {
        let (mut x_cpu, mut x_gpu) = (vec![0.0; n], vec![0.0; n]);
        let with = |problem| match LinearSolver::matrix_free(problem) {
            LinearSolver::MatrixFree(mut m) => {
                m.preconditioner = preconditioner;
                m.polynomial = polynomial;
                LinearSolver::MatrixFree(m)
            }
            direct => direct,
        };
        let mut host = with(cpu.problem());
        let mut device = with(gpu.problem());
        let a = host.solve(&mut cpu, &u, &v, &mut x_cpu, 1e-10).unwrap();
        let b = device.solve(&mut gpu, &u, &v, &mut x_gpu, 1e-10).unwrap();
        let d = relative_difference(&x_gpu, &x_cpu);
        eprintln!(
            "CG, {preconditioner:?} {polynomial:?}: host {} iterations, device {}, solutions {d:.2e} apart",
            a.iterations, b.iterations
        );
        assert!(a.iterations.abs_diff(b.iterations) <= 2, "{a:?} {b:?}");
        assert!(d <= 1e-8, "{d:e}");
        // The device path repeats bit for bit.
        let mut again = vec![0.0; n];
        device.solve(&mut gpu, &u, &v, &mut again, 1e-10).unwrap();
        assert!(
            again
                .iter()
                .zip(&x_gpu)
                .all(|(p, q)| p.to_bits() == q.to_bits())
        );
    }
}

/// A state that turns an element inside out is reported, not evaluated: every mechanics
/// kernel returns an error naming an inverted element (the lowest-numbered) and its det Fe ≤ 0.
#[test]
fn an_inverted_element_is_reported_by_every_gpu_kernel() {
    use sulcus::backend::StateError;
    let Some(gpu) = gpu_or_skip("inverted element") else {
        return;
    };
    let spec = small_shell(4, 2, 2, [1.0, 0.75, 1.0]);
    let mut cpu = CpuBackend::new(shell_problem(&spec, StressForm::Consistent));
    let mut gpu = GpuBackend::new_on(gpu, shell_problem(&spec, StressForm::Consistent)).unwrap();
    let n = cpu.problem().dofs.n_free();
    // Push one free dof 50 mm: the elements around its node fold over.
    let mut u = vec![0.0; n];
    u[n / 2] = -50.0;
    let mut r = vec![0.0; n];
    let Err(StateError::Inverted { element, je }) = gpu.residual(&u, &mut r) else {
        panic!("the GPU residual evaluated an inverted state");
    };
    assert!(je <= 0.0, "det Fe = {je}");
    assert!(cpu.residual(&u, &mut r).is_err());
    assert!(matches!(gpu.energy(&u), Err(StateError::Inverted { element: e, .. }) if e == element));
    assert!(gpu.apply_tangent(&u, &r, &mut vec![0.0; n]).is_err());
    assert!(tangent_diagonal(&mut gpu, &u, &mut vec![0.0; n]).is_err());
    // The reported element is one of those around the moved node.
    let nodes = &cpu.problem().mesh.elements[element];
    let dof = cpu.problem().dofs.dof_of_free()[n / 2] as usize / 3;
    assert!(
        nodes.contains(&(dof as u32)),
        "element {element} holds the moved node"
    );
}

#[test]
fn device_grid_transfers_match_the_rust_prolongation_and_restriction() {
    use sulcus::backend::gpu::transfer::DeviceTransfer;
    use sulcus::mesh::hierarchy::Hierarchy;
    let Some(gpu) =
        gpu_or_skip("device_grid_transfers_match_the_rust_prolongation_and_restriction")
    else {
        return;
    };
    let hierarchy = Hierarchy::shell(&small_shell(8, 2, 2, [1.0, 0.75, 1.0]), 2);
    let t = hierarchy.levels[0]
        .from_coarser
        .as_ref()
        .expect("two levels");
    let mut rng = Lcg(11);
    for components in [3, 1] {
        let (n_fine, n_coarse) = (components * t.n_fine(), components * t.n_coarse());
        let fine: Vec<f64> = (0..n_fine).map(|_| rng.next()).collect();
        let coarse: Vec<f64> = (0..n_coarse).map(|_| rng.next()).collect();
        // Every third entry prescribed on each level.
        let mask =
            |n: usize| -> Vec<f64> { (0..n).map(|i| if i % 3 == 1 { 0.0 } else { 1.0 }).collect() };
        let (fine_mask, coarse_mask) = (mask(n_fine), mask(n_coarse));

        let mut prolonged = vec![0.0; n_fine];
        t.prolong(&coarse, &mut prolonged, components);
        let expected_fine: Vec<f64> = (0..n_fine)
            .map(|i| fine[i] + fine_mask[i] * prolonged[i])
            .collect();
        let mut restricted = vec![0.0; n_coarse];
        t.restrict(&fine, &mut restricted, components);
        let expected_coarse: Vec<f64> = (0..n_coarse)
            .map(|j| coarse_mask[j] * restricted[j])
            .collect();

        let mut device = DeviceTransfer::new(&gpu, t, components).expect("fits");
        let buffer = |v: &[f64]| gpu.storage("test vector", v, true).expect("fits");
        let (fine_buf, coarse_buf) = (buffer(&fine), buffer(&coarse));
        let (fine_mask_buf, coarse_mask_buf) = (buffer(&fine_mask), buffer(&coarse_mask));
        let restricted_buf = buffer(&vec![7.0; n_coarse]);
        let read = |b: &wgpu::Buffer, n: usize| {
            let readback = gpu.readback("test readback", (8 * n) as u64);
            let mut encoder = gpu.device.create_command_encoder(&Default::default());
            encoder.copy_buffer_to_buffer(b, 0, &readback, 0, (8 * n) as u64);
            gpu.queue.submit([encoder.finish()]);
            let mut out = vec![0.0; n];
            gpu.read(&readback, &mut out);
            out
        };
        // Restrict the fine vector before the prolongation adds to it.
        let mut encoder = gpu.device.create_command_encoder(&Default::default());
        device.record_restrict(
            &gpu,
            &mut encoder,
            [&fine_buf, &restricted_buf, &coarse_mask_buf],
        );
        device.record_prolong_add(&gpu, &mut encoder, [&coarse_buf, &fine_buf, &fine_mask_buf]);
        gpu.queue.submit([encoder.finish()]);
        let (got_fine, got_coarse) = (read(&fine_buf, n_fine), read(&restricted_buf, n_coarse));
        let (e_fine, e_coarse) = (
            relative_difference(&got_fine, &expected_fine),
            relative_difference(&got_coarse, &expected_coarse),
        );
        println!("{components} components: prolong {e_fine:.1e}, restrict {e_coarse:.1e}");
        assert!(
            e_fine <= 1e-15 && e_coarse <= 1e-15,
            "{e_fine:.1e} {e_coarse:.1e}"
        );
        assert!((0..n_coarse).all(|j| coarse_mask[j] == 1.0 || got_coarse[j] == 0.0));
    }
}

#[test]
fn device_multigrid_cg_matches_host_multigrid_cg() {
    use sulcus::backend::DeviceSolve;
    use sulcus::linalg::KrylovMethod;
    use sulcus::mesh::hierarchy::Hierarchy;
    use sulcus::solve::linear::LinearSolver;
    use sulcus::solve::matrix_free::MatrixFree;
    use sulcus::solve::multigrid::{CoarseOperator, Multigrid};
    let Some(gpu) = gpu_or_skip("device multigrid") else {
        return;
    };
    // Three levels (n = 8, 4, 2): the finest and the middle one on the device, the coarsest
    // factored on the host.
    let spec = small_shell(8, 2, 2, [1.0, 0.75, 1.0]);
    let hierarchy = Hierarchy::shell(&spec, 3);
    assert_eq!(hierarchy.levels.len(), 3);
    let mut cpu = CpuBackend::new(shell_problem(&spec, StressForm::Consistent));
    let mut gpu = GpuBackend::new_on(gpu, shell_problem(&spec, StressForm::Consistent)).unwrap();
    // The first Galerkin level formed on the device, as on a hardware adapter.
    gpu.set_galerkin_on_device(true);
    let (u, v, _) = random_state(&cpu, 5);
    // Growth small enough that the cortex's compression leaves the tangent positive definite
    // (at 2 % the pressure, about 3λ · 0.02, exceeds μ and CG meets negative curvature).
    let g = cpu.problem().uniform_cortex_stretch(1.002);
    let u: Vec<f64> = u.iter().map(|x| 0.1 * x).collect();
    cpu.set_growth_stretch(&g);
    gpu.set_growth_stretch(&g);
    let n = u.len();
    // The smoothers' products in f64 and in f32 (`set_rounded_smoothing`), both coarse operators.
    let cases = [false, true].into_iter().flat_map(|rounded| {
        [CoarseOperator::Rediscretised, CoarseOperator::Galerkin].map(|o| (rounded, o))
    });
    let mut in_f64 = Vec::new();
    for (rounded, operator) in cases {
        gpu.set_rounded_smoothing(rounded).unwrap();
        let solver = |b: &dyn Backend| {
            let mg = Multigrid::new(&hierarchy, b.problem(), operator).unwrap();
            LinearSolver::MatrixFree(MatrixFree::for_form(StressForm::Consistent).multigrid(mg))
        };
        // The V-cycle runs on the device (not a host fallback).
        let mut mg = Multigrid::new(&hierarchy, gpu.problem(), operator).unwrap();
        mg.setup(&mut gpu, &u).unwrap();
        let request = DeviceSolve {
            method: KrylovMethod::Cg,
            u: &u,
            shift: None,
            b: &v,
            rtol: 1e-2,
            max_iterations: 3,
            block_jacobi: true,
            chebyshev: None,
            multigrid: Some(&mg),
            extra: None,
            mask: None,
        };
        assert!(gpu.device_krylov(&request, &mut vec![0.0; n]).is_some());

        let (mut x_cpu, mut x_gpu) = (vec![0.0; n], vec![0.0; n]);
        let (mut host, mut device) = (solver(&cpu), solver(&gpu));
        let a = host.solve(&mut cpu, &u, &v, &mut x_cpu, 1e-10).unwrap();
        let b = device.solve(&mut gpu, &u, &v, &mut x_gpu, 1e-10).unwrap();
        let d = relative_difference(&x_gpu, &x_cpu);
        eprintln!(
            "multigrid CG ({operator:?}, f32 smoothing {rounded}): host {} iterations, device {}, solutions {d:.2e} apart",
            a.iterations, b.iterations
        );
        let mut kx = vec![0.0; n];
        cpu.apply_tangent(&u, &x_cpu, &mut kx).unwrap();
        let residual = relative_difference(&kx, &v);
        eprintln!("host residual {residual:.2e}");
        assert!(residual < 1e-8, "{residual:e}");
        let mut block_jacobi = LinearSolver::matrix_free(cpu.problem());
        let bj = block_jacobi
            .solve(&mut cpu, &u, &v, &mut kx, 1e-10)
            .unwrap();
        eprintln!("block Jacobi CG: {} iterations", bj.iterations);
        assert!(2 * a.iterations < bj.iterations, "{a:?} {bj:?}");
        assert!(a.iterations.abs_diff(b.iterations) <= 1, "{a:?} {b:?}");
        assert!(d <= 1e-8, "{d:e}");
        let mut again = vec![0.0; n];
        device.solve(&mut gpu, &u, &v, &mut again, 1e-10).unwrap();
        assert!(
            again
                .iter()
                .zip(&x_gpu)
                .all(|(p, q)| p.to_bits() == q.to_bits())
        );
        // The f32 smoothers change the iterates in round-off, no more.
        match rounded {
            false => in_f64.push(x_gpu),
            true => assert_ne!(x_gpu, in_f64.remove(0), "{operator:?}: f32 smoothing"),
        }
    }
}

#[test]
fn multigrid_levels_beyond_the_binding_limit_fall_back_to_the_host_cycle() {
    use sulcus::backend::DeviceSolve;
    use sulcus::backend::gpu::element_matrix::PACKED_ELEMENT_MATRIX;
    use sulcus::linalg::KrylovMethod;
    use sulcus::mesh::hierarchy::Hierarchy;
    use sulcus::solve::linear::LinearSolver;
    use sulcus::solve::matrix_free::MatrixFree;
    use sulcus::solve::multigrid::{CoarseOperator, Multigrid};
    let Some(gpu) = gpu_or_skip("multigrid fallback") else {
        return;
    };
    let spec = small_shell(8, 2, 2, [1.0, 0.75, 1.0]);
    let hierarchy = Hierarchy::shell(&spec, 3);
    // A device that binds every fine-level array but not the middle level's element matrices,
    // as lavapipe's 128 MiB cannot at ellipsoid-radial-07's n = 64.
    let matrices = 8 * PACKED_ELEMENT_MATRIX * hierarchy.levels[1].mesh.n_elements();
    let mut small = gpu;
    small.limits.max_storage_buffer_binding_size = matrices as u64 - 8;
    let mut cpu = CpuBackend::new(shell_problem(&spec, StressForm::Consistent));
    let mut gpu = GpuBackend::new_on(small, shell_problem(&spec, StressForm::Consistent)).unwrap();
    let (u, v, _) = random_state(&cpu, 5);
    let g = cpu.problem().uniform_cortex_stretch(1.002);
    let u: Vec<f64> = u.iter().map(|x| 0.1 * x).collect();
    cpu.set_growth_stretch(&g);
    gpu.set_growth_stretch(&g);
    let n = u.len();
    let solver = |b: &dyn Backend| {
        let mg = Multigrid::new(&hierarchy, b.problem(), CoarseOperator::Galerkin).unwrap();
        LinearSolver::MatrixFree(MatrixFree::for_form(StressForm::Consistent).multigrid(mg))
    };
    let mut mg = Multigrid::new(&hierarchy, gpu.problem(), CoarseOperator::Galerkin).unwrap();
    mg.setup(&mut gpu, &u).unwrap();
    let request = DeviceSolve {
        method: KrylovMethod::Cg,
        u: &u,
        shift: None,
        b: &v,
        rtol: 1e-2,
        max_iterations: 3,
        block_jacobi: true,
        chebyshev: None,
        multigrid: Some(&mg),
        extra: None,
        mask: None,
    };
    // Refused, and refused again without another try.
    assert!(gpu.device_krylov(&request, &mut vec![0.0; n]).is_none());
    assert!(gpu.device_krylov(&request, &mut vec![0.0; n]).is_none());
    // The host's V-cycle over the device's tangent products solves the same system.
    let (mut x_cpu, mut x_gpu) = (vec![0.0; n], vec![0.0; n]);
    let (mut host, mut fallback) = (solver(&cpu), solver(&gpu));
    let a = host.solve(&mut cpu, &u, &v, &mut x_cpu, 1e-10).unwrap();
    let b = fallback.solve(&mut gpu, &u, &v, &mut x_gpu, 1e-10).unwrap();
    let d = relative_difference(&x_gpu, &x_cpu);
    eprintln!(
        "multigrid fallback: host {} iterations, device products under the host cycle {}, solutions {d:.2e} apart",
        a.iterations, b.iterations
    );
    let mut kx = vec![0.0; n];
    cpu.apply_tangent(&u, &x_gpu, &mut kx).unwrap();
    let residual = relative_difference(&kx, &v);
    assert!(residual < 1e-8, "{residual:e}");
    assert!(a.iterations.abs_diff(b.iterations) <= 1, "{a:?} {b:?}");
    assert!(d <= 1e-8, "{d:e}");
}

/// The device's Galerkin pass (`shaders/galerkin.wgsl`) against the host's (`fem::galerkin`)
/// on a grown, strained hemi-ellipsoid and its once-coarsened level, ν = 0.49: the same coarse
/// element matrices to 1e-12 of the largest entry; and an inverted fine element is reported.
#[test]
fn the_device_galerkin_pass_matches_the_host_pass() {
    use sulcus::backend::StateError;
    use sulcus::fem::galerkin::corners_in_parents;
    use sulcus::mesh::hierarchy::Hierarchy;
    let Some(gpu) = gpu_or_skip("the_device_galerkin_pass_matches_the_host_pass") else {
        return;
    };
    let spec = small_shell(8, 2, 4, [1.0, 0.75, 1.0]);
    let hierarchy = Hierarchy::shell(&spec, 2);
    let transfer = hierarchy.levels[0].from_coarser.as_ref().unwrap();
    let (fine_mesh, coarse_mesh) = (&hierarchy.levels[0].mesh, &hierarchy.levels[1].mesh);
    // Every prolongation of the shell hierarchy is trilinear in its parent, so the pass runs on
    // the device.
    assert!(corners_in_parents(fine_mesh, coarse_mesh, transfer).is_some());
    let problem = || {
        sulcus::backend::MechanicsProblem::with_standard_constraints(
            fine_mesh.clone(),
            common::PAPER_MATERIAL,
            StressForm::Consistent,
        )
        .unwrap()
    };
    let mut cpu = CpuBackend::new(problem());
    let mut device = GpuBackend::new_on(gpu, problem()).unwrap();
    // The software adapter forms the level on the host unless told otherwise.
    device.set_galerkin_on_device(true);
    let (u, _, g) = random_state(&cpu, 5);
    let u: Vec<f64> = u.iter().map(|x| 0.05 * x).collect();
    cpu.set_growth_stretch(&g);
    device.set_growth_stretch(&g);
    let host = cpu
        .galerkin_operator(&u, coarse_mesh, transfer)
        .unwrap()
        .unwrap();
    let on_device = device
        .galerkin_operator(&u, coarse_mesh, transfer)
        .unwrap()
        .unwrap();
    let d = relative_difference(&on_device, &host);
    eprintln!("Galerkin pass: device against host {d:.1e}");
    assert!(d <= 1e-12, "{d:e}");
    // In dispatches of 7 coarse elements (the last one short), as where a level's triangles
    // exceed one storage binding: the same bits.
    device.set_galerkin_batch(7);
    assert_ne!(coarse_mesh.n_elements() % 7, 0);
    let batched = device
        .galerkin_operator(&u, coarse_mesh, transfer)
        .unwrap()
        .unwrap();
    assert!(
        batched
            .iter()
            .zip(&on_device)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );

    // The host pass of the same backend (the Rust twins' element tangents).
    device.set_galerkin_on_device(false);
    let on_host = device
        .galerkin_operator(&u, coarse_mesh, transfer)
        .unwrap()
        .unwrap();
    let d = relative_difference(&on_host, &host);
    assert!(d <= 1e-12, "{d:e}");
    device.set_galerkin_on_device(true);

    let n = u.len();
    let mut inverted = u.clone();
    inverted[n / 2] = -50.0;
    let result = device.galerkin_operator(&inverted, coarse_mesh, transfer);
    assert!(
        matches!(result, Some(Err(StateError::Inverted { je, .. })) if je <= 0.0),
        "an inverted fine element is reported"
    );
}

/// The device vector space op by op against the host space, over more entries than one pass of
/// the reduction covers; then one CG and one GMRES, the same code on both spaces, on a diagonal
/// operator (the space's Jacobi kernel with the inverse of D as its inverse… of D⁻¹), with the
/// same iteration counts and solutions to rounding.
#[test]
fn the_device_space_matches_the_host_space_and_runs_the_same_krylov_methods() {
    use sulcus::backend::gpu::space::DeviceSpace;
    use sulcus::linalg::cg::cg;
    use sulcus::linalg::gmres::{Gmres, Orthogonalisation};
    use sulcus::linalg::operator::HostFn;
    use sulcus::linalg::{HostSpace, KrylovStop, VectorSpace};
    let Some(gpu) = gpu_or_skip("device space") else {
        return;
    };
    let n = 300_007;
    let mut rng = Lcg(43);
    let mut random = || -> Vec<f64> { (0..n).map(|_| rng.next()).collect() };
    let (x, y) = (random(), random());
    let mut mask: Vec<f64> = random().iter().map(|&v| f64::from(v > 0.0)).collect();
    mask[0] = 0.0;
    let mut device = DeviceSpace::new(&gpu, n, n).unwrap();
    let mut host = HostSpace::new(n);
    let upload = |space: &mut DeviceSpace, v: &[f64]| {
        let buffer = space.zeros();
        space.upload(&buffer, v);
        buffer
    };
    let (dx, mut dy, dmask) = (
        upload(&mut device, &x),
        upload(&mut device, &y),
        upload(&mut device, &mask),
    );
    let mut hy = y.clone();
    device.axpby(0.3, &dx, -1.7, &mut dy);
    host.axpby(0.3, &x, -1.7, &mut hy);
    device.xpay(&dx, 2.5, &mut dy);
    host.xpay(&x, 2.5, &mut hy);
    device.axpy(-0.25, &dx, &mut dy);
    host.axpy(-0.25, &x, &mut hy);
    device.scale(1.0 / 3.0, &mut dy);
    host.scale(1.0 / 3.0, &mut hy);
    // NaN outside the mask does not survive it.
    hy[0] = f64::NAN;
    device.upload(&dy, &hy);
    device.mask(&dmask, &mut dy);
    host.mask(&mask, &mut hy);
    let mut back = vec![0.0; n];
    device.download(&dy, &mut back);
    assert!(back.iter().all(|v| v.is_finite()));
    for i in 0..n {
        assert_eq!(
            back[i].to_bits(),
            hy[i].to_bits(),
            "entry {i}: {} {}",
            back[i],
            hy[i]
        );
    }
    let dots = device.dots(&[(&dx, &dy), (&dy, &dy)]);
    let expected = host.dots(&[(&x, &hy), (&hy, &hy)]);
    for (d, h) in dots.iter().zip(&expected) {
        assert!((d - h).abs() <= 1e-13 * h.abs().max(1.0), "{d} against {h}");
    }

    // A = diag(1 + i mod 97), b = 1: A through the space's Jacobi kernel with A in its inverse.
    let m = 5_000;
    let a: Vec<f64> = (0..m).map(|i| 1.0 + (i % 97) as f64).collect();
    let b = vec![1.0; m];
    let mut device = DeviceSpace::new(&gpu, m, m).unwrap();
    let inverse = device.inverse.clone();
    device.upload(&inverse, &a);
    let db = upload(&mut device, &b);
    let host_a = |v: &[f64], w: &mut [f64]| {
        w.iter_mut()
            .zip(v)
            .zip(&a)
            .for_each(|((w, v), a)| *w = a * v)
    };
    let copy = |r: &[f64], z: &mut [f64]| z.copy_from_slice(r);
    let space = &mut HostSpace::new(m);
    let mut hx = vec![0.0; m];
    let Ok(h) = cg(
        space,
        &mut HostFn(host_a),
        &mut HostFn(copy),
        &b,
        &mut hx,
        1e-10,
        500,
    );
    let mut dx = device.zeros();
    let Ok(d) = cg(
        &mut device,
        &mut Diagonal,
        &mut CopyOf,
        &db,
        &mut dx,
        1e-10,
        500,
    );
    assert_eq!(h.stop, KrylovStop::Converged);
    assert_eq!(
        (d.stop, d.iterations),
        (h.stop, h.iterations),
        "{d:?} {h:?}"
    );
    let mut solution = vec![0.0; m];
    device.download(&dx, &mut solution);
    let gap = relative_error(&solution, &hx);
    assert!(gap < 1e-12, "CG solutions {gap:.2e} apart");

    let mut hx = vec![0.0; m];
    let mut gmres = Gmres::new(space, 20, Orthogonalisation::ClassicalTwice);
    let Ok(h) = gmres.solve(
        space,
        &mut HostFn(host_a),
        &mut HostFn(copy),
        &b,
        &mut hx,
        1e-10,
        500,
    );
    let mut dx = device.zeros();
    let mut gmres = Gmres::new(&mut device, 20, Orthogonalisation::ClassicalTwice);
    let Ok(d) = gmres.solve(
        &mut device,
        &mut Diagonal,
        &mut CopyOf,
        &db,
        &mut dx,
        1e-10,
        500,
    );
    assert_eq!(h.stop, KrylovStop::Converged);
    assert_eq!(
        (d.stop, d.iterations),
        (h.stop, h.iterations),
        "{d:?} {h:?}"
    );
    device.download(&dx, &mut solution);
    let gap = relative_error(&solution, &hx);
    assert!(gap < 1e-12, "GMRES solutions {gap:.2e} apart");
}

/// y = D x, D the inverse the space holds (its diagonal Jacobi kernel).
struct Diagonal;

impl sulcus::linalg::LinearOperator<sulcus::backend::gpu::space::DeviceSpace> for Diagonal {
    type Error = std::convert::Infallible;
    fn apply(
        &mut self,
        space: &mut sulcus::backend::gpu::space::DeviceSpace,
        x: &wgpu::Buffer,
        y: &mut wgpu::Buffer,
    ) -> Result<(), Self::Error> {
        use sulcus::linalg::Preconditioner;
        sulcus::backend::gpu::space::Jacobi { blocks: false }.apply(space, x, y)
    }
}

/// M = I on the device space.
struct CopyOf;

impl sulcus::linalg::Preconditioner<sulcus::backend::gpu::space::DeviceSpace> for CopyOf {
    type Error = std::convert::Infallible;
    fn apply(
        &mut self,
        space: &mut sulcus::backend::gpu::space::DeviceSpace,
        r: &wgpu::Buffer,
        z: &mut wgpu::Buffer,
    ) -> Result<(), Self::Error> {
        use sulcus::linalg::VectorSpace;
        space.copy(r, z);
        Ok(())
    }
}
