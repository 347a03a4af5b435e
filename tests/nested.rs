//! The coarse predictor (`solve::nested`): the maps between two levels, and a growth step whose
//! Newton solve starts from the coarse solution prolonged and ends at the same equilibrium as
//! the solve without it.

mod common;

use common::{Lcg, PAPER_MATERIAL, relative_error, small_shell};
use sulcus::backend::cpu::CpuBackend;
use sulcus::backend::{Backend, MechanicsProblem};
use sulcus::fem::hex::QPS;
use sulcus::mesh::hierarchy::Hierarchy;
use sulcus::physics::growth::{GrowthLaw, growth_stretch};
use sulcus::physics::mechanics::StressForm;
use sulcus::solve::coupled::{Drag, Mechanics, Origin, Start};
use sulcus::solve::damping::Damped;
use sulcus::solve::level_maps::LevelMaps;
use sulcus::solve::linear::LinearSolver;
use sulcus::solve::nested::CoarsePredictor;
use sulcus::solve::newton::NewtonSettings;

fn problems(hierarchy: &Hierarchy) -> (MechanicsProblem, MechanicsProblem) {
    let problem = |k: usize| {
        MechanicsProblem::with_standard_constraints(
            hierarchy.levels[k].mesh.clone(),
            PAPER_MATERIAL,
            StressForm::Consistent,
        )
        .unwrap()
    };
    (problem(0), problem(1))
}

fn maps(hierarchy: &Hierarchy, fine: &MechanicsProblem, coarse: &MechanicsProblem) -> LevelMaps {
    LevelMaps::new(
        hierarchy.levels[0].from_coarser.as_ref().unwrap(),
        (&fine.mesh, &fine.dofs),
        (&coarse.mesh, &coarse.dofs),
    )
}

#[test]
fn a_prolonged_coarse_state_injects_back_to_itself_and_growth_restricts_to_the_covering_element() {
    let hierarchy = Hierarchy::shell(&small_shell(8, 2, 2, [1.0, 0.75, 1.0]), 2);
    let (fine, coarse) = problems(&hierarchy);
    let maps = maps(&hierarchy, &fine, &coarse);

    let mut rng = Lcg(3);
    let u_coarse: Vec<f64> = (0..coarse.dofs.n_free()).map(|_| rng.next()).collect();
    let mut u_fine = vec![0.0; fine.dofs.n_free()];
    maps.transfer.prolong_add(&u_coarse, &mut u_fine);
    assert_eq!(maps.inject(&u_fine), u_coarse);

    // g per fine element: the element's index, so the coarse value names the element it came
    // from; that element must hold the coarse quadrature point.
    let g_fine: Vec<f64> = (0..fine.mesh.n_elements())
        .flat_map(|e| [e as f64; QPS])
        .collect();
    let mut g_coarse = vec![0.0; coarse.n_qps()];
    maps.restrict_growth(&g_fine, &mut g_coarse);
    for (p, &g) in g_coarse.iter().enumerate() {
        let child = g as usize;
        assert_eq!(g, child as f64, "a mean of one element's values");
        let x = coarse.geometry.points[p].x;
        let corners = fine.mesh.elements[child].map(|a| fine.mesh.nodes[a as usize]);
        let centre = corners.iter().sum::<glam::DVec3>() / 8.0;
        let size = corners
            .iter()
            .map(|c| c.distance(centre))
            .fold(0.0, f64::max);
        assert!(
            x.distance(centre) < size,
            "coarse point {p} at {x} lies outside fine element {child}"
        );
    }
}

fn mechanics(problem: MechanicsProblem, xi: f64) -> Mechanics {
    let linear = LinearSolver::direct(&problem);
    let drag = Some(Drag::new(&problem, xi));
    Mechanics {
        backend: Box::new(CpuBackend::new(problem)),
        linear,
        settings: NewtonSettings {
            rtol: 1e-11,
            atol: 1e-9,
            max_iterations: 40,
        },
        drag,
        contact: None,
        coarse: None,
    }
}

#[test]
fn a_growth_step_from_the_coarse_prediction_reaches_the_same_equilibrium_in_fewer_iterations() {
    let hierarchy = Hierarchy::shell(&small_shell(8, 2, 2, [1.0, 0.75, 1.0]), 2);
    let (fine, coarse) = problems(&hierarchy);
    let maps = maps(&hierarchy, &fine, &coarse);
    let g = fine.uniform_cortex_stretch(growth_stretch(GrowthLaw::Sqrt, 1.8));
    let n = fine.dofs.n_free();

    let (fine_again, _) = problems(&hierarchy);
    let mut plain = mechanics(fine_again, 10.0);
    let mut predicted = mechanics(fine, 10.0);
    predicted.coarse = Some(Box::new(CoarsePredictor::new(
        mechanics(coarse, 10.0),
        maps,
    )));

    let zeros = vec![0.0; n];
    let start = Start {
        u: &zeros,
        u_rate: &zeros,
        dt: 1.0,
    };
    let mut u_plain = zeros.clone();
    let plain_stats = plain
        .equilibrate(&start, &g, &mut u_plain, &mut |_| {})
        .unwrap();
    let mut u_predicted = zeros.clone();
    let predicted_stats = predicted
        .equilibrate(&start, &g, &mut u_predicted, &mut |_| {})
        .unwrap();

    eprintln!(
        "Newton: {} from the prediction (and {} on the coarse mesh), {} without",
        predicted_stats.newton.iterations,
        predicted.coarse_newton_iterations(),
        plain_stats.newton.iterations
    );
    assert!(predicted.coarse_newton_iterations() > 0);
    assert_eq!(predicted_stats.origin, Origin::Coarse);
    assert_eq!(plain_stats.origin, Origin::Extrapolated);
    let distance = relative_error(&u_predicted, &u_plain);
    assert!(distance < 1e-8, "the equilibria differ by {distance:.3e}");
    assert!(
        predicted_stats.newton.iterations < plain_stats.newton.iterations,
        "Newton took {} iterations from the prediction, {} without",
        predicted_stats.newton.iterations,
        plain_stats.newton.iterations
    );
}

#[test]
fn the_coarse_correction_descends_the_finer_incremental_potential() {
    let hierarchy = Hierarchy::shell(&small_shell(8, 2, 2, [1.0, 0.75, 1.0]), 2);
    let (fine, coarse) = problems(&hierarchy);
    let maps = maps(&hierarchy, &fine, &coarse);
    let g = fine.uniform_cortex_stretch(growth_stretch(GrowthLaw::Sqrt, 1.8));
    let (xi, dt) = (10.0, 1.0);
    let coefficient: Vec<f64> = Drag::new(&fine, xi)
        .xi_volume
        .iter()
        .map(|v| v / dt)
        .collect();
    let mut backend = CpuBackend::new(fine);
    backend.set_growth_stretch(&g);
    let n = backend.problem().dofs.n_free();
    let zeros = vec![0.0; n];
    let mut assembly = None;
    let mut damped = Damped {
        inner: &mut backend,
        coefficient: &coefficient,
        start: &zeros,
        assembly: &mut assembly,
    };
    // A finer state off equilibrium: a small random displacement from rest.
    let mut rng = Lcg(11);
    let u: Vec<f64> = (0..n).map(|_| 1e-3 * rng.next()).collect();
    let mut r = vec![0.0; n];
    damped.residual(&u, &mut r).unwrap();
    let e0 = damped.energy(&u).unwrap();

    let mut predictor = CoarsePredictor::new(mechanics(coarse, xi), maps);
    let d = predictor.correct(dt, &g, &u, &r).expect("a correction");
    let slope = r.iter().zip(&d).map(|(a, b)| a * b).sum::<f64>();
    let corrected: Vec<f64> = u.iter().zip(&d).map(|(a, b)| a + b).collect();
    let e1 = damped.energy(&corrected).unwrap();
    eprintln!(
        "slope {slope:.3e}, E {e0:.6e} → {e1:.6e} by the full correction ({} coarse Newton iterations)",
        predictor.newton_iterations
    );
    assert!(slope < 0.0, "not a descent direction: slope {slope:e}");
    assert!(e1 < e0, "the full correction raises E: {e0} → {e1}");
}
