//! Tiny fixed-size linear algebra for the hot loop (no allocation, no pivoting
//! surprises: the matrices here are mass matrices, symmetric positive definite
//! or nearly so).
//!
//! Hand-written on purpose, where the rest of shoal uses nalgebra (the twin
//! service's estimator, the calibration's Levenberg-Marquardt): nalgebra's
//! `Matrix3::try_inverse` in its place made `Twin::step` 5 % slower
//! (2.32 vs 2.20 us, `cargo bench -p shoal-twin --bench step`, 2026-12-15,
//! same machine, back to back), and this solve runs in every substep.

/// Solve a 3x3 system by Cramer's rule.
#[inline]
pub fn solve3(a: [[f64; 3]; 3], b: [f64; 3]) -> [f64; 3] {
    let det = a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
        - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
        + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0]);
    let inv = 1.0 / det;
    let dx = b[0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
        - a[0][1] * (b[1] * a[2][2] - a[1][2] * b[2])
        + a[0][2] * (b[1] * a[2][1] - a[1][1] * b[2]);
    let dy = a[0][0] * (b[1] * a[2][2] - a[1][2] * b[2])
        - b[0] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
        + a[0][2] * (a[1][0] * b[2] - b[1] * a[2][0]);
    let dz = a[0][0] * (a[1][1] * b[2] - b[1] * a[2][1])
        - a[0][1] * (a[1][0] * b[2] - b[1] * a[2][0])
        + b[0] * (a[1][0] * a[2][1] - a[1][1] * a[2][0]);
    [dx * inv, dy * inv, dz * inv]
}

#[cfg(test)]
mod tests {
    #[test]
    fn solves() {
        let a = [[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]];
        let x = [1.0, -2.0, 3.0];
        let b = [
            a[0][0] * x[0] + a[0][1] * x[1] + a[0][2] * x[2],
            a[1][0] * x[0] + a[1][1] * x[1] + a[1][2] * x[2],
            a[2][0] * x[0] + a[2][1] * x[1] + a[2][2] * x[2],
        ];
        let y = super::solve3(a, b);
        for i in 0..3 {
            assert!((x[i] - y[i]).abs() < 1e-12);
        }
    }
}
