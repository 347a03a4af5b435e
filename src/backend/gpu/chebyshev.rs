//! The Chebyshev–block-Jacobi preconditioner with its vectors on the device: the recurrence of
//! `solve::matrix_free::Preconditioning::apply` (coefficients from `ChebyshevPolynomial::steps`), each
//! tangent product by the Krylov method's own operator, recorded into the method's command
//! encoder with no read-back.

use super::device::Gpu;
use super::krylov::DeviceOperator;
use super::vectors::{VectorKernel, VectorKernels};
use crate::linalg::chebyshev::ChebyshevPolynomial;

/// Coefficient slots: 1/θ, −1, 1, then two per step.
pub fn slots(steps: usize) -> usize {
    3 + 2 * steps
}

struct Step {
    /// d ← keep d + add s
    d_update: wgpu::BindGroup,
}

/// z ← p(D⁻¹K) D⁻¹ r for one (r, z) pair of the Krylov method's buffers.
pub struct DeviceChebyshev {
    /// The first coefficient slot this smoother owns.
    base: usize,
    steps: Vec<Step>,
    d: wgpu::Buffer,
    z: wgpu::Buffer,
    d_is_m_inv_r: wgpu::BindGroup,
    z_is_d_over_theta: wgpu::BindGroup,
    finish: wgpu::BindGroup,
    residual: wgpu::BindGroup,
    s_is_m_inv_residual: wgpu::BindGroup,
    z_plus_d: wgpu::BindGroup,
}

impl DeviceChebyshev {
    /// For `operator` (whose input and output it overwrites) and the vectors' kernels, with its
    /// coefficients from slot `base` on.
    pub fn new(
        gpu: &Gpu,
        vectors: &VectorKernels,
        operator: &dyn DeviceOperator,
        r: &wgpu::Buffer,
        z: &wgpu::Buffer,
        base: usize,
        n_steps: usize,
    ) -> Self {
        let (input, output) = (operator.input(), operator.output());
        let d = vectors.vector(gpu, "chebyshev d");
        let s = vectors.vector(gpu, "chebyshev s");
        let g = |a, b, c, k| vectors.group(gpu, a, b, c, k, 0);
        let steps = (0..n_steps)
            .map(|i| Step {
                d_update: g(&s, &d, &s, base + 3 + 2 * i),
            })
            .collect();
        DeviceChebyshev {
            d_is_m_inv_r: g(r, &d, r, base),
            z_is_d_over_theta: g(&d, z, &d, base),
            finish: g(input, output, input, base),
            residual: g(r, output, r, base + 1),
            s_is_m_inv_residual: g(output, &s, output, base),
            z_plus_d: g(&d, z, &d, base + 2),
            base,
            steps,
            z: z.clone(),
            d,
        }
    }

    /// The degree of the polynomials it applies.
    pub fn degree(&self) -> usize {
        self.steps.len() + 1
    }

    /// Writes the coefficients of `polynomial` (of the degree this was made for) for λ_max of
    /// D⁻¹K.
    pub fn set_lambda_max(
        &self,
        gpu: &Gpu,
        vectors: &VectorKernels,
        polynomial: ChebyshevPolynomial,
        lambda_max: f64,
    ) {
        let (theta, steps) = polynomial.steps(lambda_max);
        assert_eq!(steps.len(), self.steps.len(), "the degree is fixed");
        let mut c = vec![1.0 / theta, -1.0, 1.0];
        for (keep, add) in steps {
            c.extend([add, keep]);
        }
        vectors.set_coefficients(gpu, self.base, &c);
    }

    /// Records z ← M⁻¹ r (the operator's input and output are overwritten).
    pub fn record(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        vectors: &VectorKernels,
        operator: &dyn DeviceOperator,
    ) {
        let n = (8 * vectors.n) as u64;
        vectors.record(encoder, VectorKernel::BlockPrecondition, &self.d_is_m_inv_r);
        vectors.record(encoder, VectorKernel::Scale, &self.z_is_d_over_theta);
        encoder.copy_buffer_to_buffer(&self.z, 0, &self.d, 0, n);
        for step in &self.steps {
            encoder.copy_buffer_to_buffer(&self.z, 0, operator.input(), 0, n);
            operator.record_product(encoder);
            vectors.record(encoder, VectorKernel::FinishProduct, &self.finish);
            // output ← r − K z
            vectors.record(encoder, VectorKernel::Xpay, &self.residual);
            vectors.record(
                encoder,
                VectorKernel::BlockPrecondition,
                &self.s_is_m_inv_residual,
            );
            vectors.record(encoder, VectorKernel::Axpby, &step.d_update);
            vectors.record(encoder, VectorKernel::Axpy, &self.z_plus_d);
        }
    }
}
