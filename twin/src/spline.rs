//! The smooth tail midline of Fig. 9(b): the paper replaces the four rigid links
//! of the 3R PRBM with a spline "fitted to the body curve". Here it is the cubic
//! spline through the PRBM points O, P_0..P_3, parameterised by chord length,
//! with the boundary conditions of the beam it stands for:
//! - clamped at the base: it leaves O along the first link (link 0 is the part
//!   of the tail fixed to the last vertebra, so it has the beam's base slope);
//! - free at the trailing edge: zero curvature there, as the tip of a beam that
//!   carries no moment.
//!
//! With these ends the spline is the unique C2 cubic through the points (a
//! clamped/natural cubic B-spline interpolant).

/// `samples_per_link` points per link of the curve through `points` (at least
/// two points), leaving `points[0]` along `start_tangent`; the first and last
/// points are exact. Returns the points themselves for fewer than 2 samples.
pub fn tail_midline(
    points: &[[f64; 2]],
    start_tangent: [f64; 2],
    samples_per_link: usize,
) -> Vec<[f64; 2]> {
    let n = points.len();
    if n < 2 || samples_per_link < 1 {
        return points.to_vec();
    }
    // Chord-length parameter (a spline in arc length to first order).
    let mut s = vec![0.0; n];
    for i in 1..n {
        let d = [
            points[i][0] - points[i - 1][0],
            points[i][1] - points[i - 1][1],
        ];
        s[i] = s[i - 1] + d[0].hypot(d[1]).max(1e-12);
    }
    let tn = start_tangent[0].hypot(start_tangent[1]);
    let t0 = if tn > 0.0 {
        [start_tangent[0] / tn, start_tangent[1] / tn]
    } else {
        let d = [points[1][0] - points[0][0], points[1][1] - points[0][1]];
        [d[0] / (s[1] - s[0]), d[1] / (s[1] - s[0])]
    };
    let coord = |k: usize| -> Vec<f64> { points.iter().map(|p| p[k]).collect() };
    let (x, y) = (coord(0), coord(1));
    let mx = second_derivatives(&s, &x, t0[0]);
    let my = second_derivatives(&s, &y, t0[1]);
    let mut out = Vec::with_capacity((n - 1) * samples_per_link + 1);
    for i in 0..n - 1 {
        let hseg = s[i + 1] - s[i];
        for k in 0..samples_per_link {
            let u = s[i] + hseg * k as f64 / samples_per_link as f64;
            out.push([eval(&s, &x, &mx, i, u), eval(&s, &y, &my, i, u)]);
        }
    }
    out.push(points[n - 1]);
    out
}

/// Second derivatives M_i of the cubic spline through (s_i, v_i) with first
/// derivative `d0` at the start and M = 0 at the end (Thomas algorithm).
fn second_derivatives(s: &[f64], v: &[f64], d0: f64) -> Vec<f64> {
    let n = s.len();
    let h: Vec<f64> = (0..n - 1).map(|i| s[i + 1] - s[i]).collect();
    // Rows a_i M_{i-1} + b_i M_i + c_i M_{i+1} = r_i.
    let (mut a, mut b, mut c, mut r) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    // Clamped start: 2 h0 M0 + h0 M1 = 6 ((v1 - v0)/h0 - d0).
    b[0] = 2.0 * h[0];
    c[0] = h[0];
    r[0] = 6.0 * ((v[1] - v[0]) / h[0] - d0);
    for i in 1..n - 1 {
        a[i] = h[i - 1];
        b[i] = 2.0 * (h[i - 1] + h[i]);
        c[i] = h[i];
        r[i] = 6.0 * ((v[i + 1] - v[i]) / h[i] - (v[i] - v[i - 1]) / h[i - 1]);
    }
    // Natural end: M_{n-1} = 0.
    b[n - 1] = 1.0;
    for i in 1..n {
        let w = a[i] / b[i - 1];
        b[i] -= w * c[i - 1];
        r[i] -= w * r[i - 1];
    }
    let mut m = vec![0.0; n];
    m[n - 1] = r[n - 1] / b[n - 1];
    for i in (0..n - 1).rev() {
        m[i] = (r[i] - c[i] * m[i + 1]) / b[i];
    }
    m
}

/// The spline on segment i at parameter u.
fn eval(s: &[f64], v: &[f64], m: &[f64], i: usize, u: f64) -> f64 {
    let h = s[i + 1] - s[i];
    let (a, b) = ((s[i + 1] - u) / h, (u - s[i]) / h);
    a * v[i] + b * v[i + 1] + ((a * a * a - a) * m[i] + (b * b * b - b) * m[i + 1]) * h * h / 6.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_straight_chain_gives_a_straight_line_through_its_points() {
        let pts = [
            [0.0, 0.0],
            [0.011, 0.0],
            [0.0495, 0.0],
            [0.0935, 0.0],
            [0.11, 0.0],
        ];
        let c = tail_midline(&pts, [1.0, 0.0], 8);
        assert_eq!(c.len(), 4 * 8 + 1);
        assert!(c.iter().all(|p| p[1].abs() < 1e-15), "{c:?}");
        for (k, p) in pts.iter().enumerate() {
            let q = c[(k * 8).min(c.len() - 1)];
            assert!((q[0] - p[0]).abs() < 1e-15 && (q[1] - p[1]).abs() < 1e-15);
        }
    }

    #[test]
    fn points_on_an_arc_give_the_arc() {
        // Five points on a circle of radius 0.1 m, leaving the origin along +x:
        // the spline stays within 0.5 mm of the circle and leaves along +x.
        let r = 0.1;
        let angles = [0.0, 0.1, 0.45, 0.85, 1.0];
        let pts: Vec<[f64; 2]> = angles
            .iter()
            .map(|&a: &f64| [r * a.sin(), r * (1.0 - a.cos())])
            .collect();
        let c = tail_midline(&pts, [1.0, 0.0], 16);
        for p in &c {
            let off = (p[0].hypot(p[1] - r) - r).abs();
            assert!(off < 5e-4, "{p:?} is {off} m off the circle");
        }
        let d = [c[1][0] - c[0][0], c[1][1] - c[0][1]];
        assert!((d[1] / d[0]).abs() < 0.02, "start slope {}", d[1] / d[0]);
    }

    #[test]
    fn degenerate_input_is_returned_as_it_is() {
        assert_eq!(tail_midline(&[[1.0, 2.0]], [1.0, 0.0], 8), vec![[1.0, 2.0]]);
        let two = [[0.0, 0.0], [1.0, 0.0]];
        let c = tail_midline(&two, [0.0, 0.0], 4);
        assert_eq!(c.len(), 5);
        assert!(c.iter().all(|p| p[1] == 0.0 && p[0].is_finite()));
    }
}
