//! An orthographic camera fitted to the surface: the view's direction and up vector, the
//! surface's bounding box centred in the plot area with a 5 % margin.

use super::View;
use glam::DVec3;

/// A rectangle of the canvas in pixels: left, top, width, height.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Area {
    pub x: f64,
    pub y: f64,
    pub width: f64,
    pub height: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Screen axes in world space: right, up, and towards the viewer.
    pub right: DVec3,
    pub up: DVec3,
    pub toward_viewer: DVec3,
    pub centre: DVec3,
    /// World length per pixel.
    pub pixel: f64,
    /// Depth range of the surface along `toward_viewer`, about the centre.
    pub depth: (f64, f64),
    pub area: Area,
}

/// The light: from behind the viewer's right shoulder, above.
pub fn light(camera: &Camera) -> DVec3 {
    (camera.toward_viewer + 0.5 * camera.up + 0.3 * camera.right).normalize()
}

/// Lambert shading, lit from both sides (a fold's flank can face away from the light):
/// ambient 0.3 plus 0.7 |n · l|.
pub fn shade(normal: DVec3, light: DVec3) -> f64 {
    0.3 + 0.7 * normal.normalize_or_zero().dot(light).abs()
}

impl Camera {
    pub fn fit(view: View, points: &[DVec3], area: Area) -> Camera {
        let (toward_viewer, up_hint) = match view {
            View::Lateral => (DVec3::Y, DVec3::X),
            View::Superior => (DVec3::X, DVec3::Z),
            View::Isometric => (DVec3::ONE.normalize(), DVec3::X),
        };
        let right = up_hint.cross(toward_viewer).normalize();
        let up = toward_viewer.cross(right);
        let (lo, hi) = points.iter().fold(
            (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
            |(lo, hi), &p| (lo.min(p), hi.max(p)),
        );
        let centre = if points.is_empty() {
            DVec3::ZERO
        } else {
            0.5 * (lo + hi)
        };
        let extent = |axis: DVec3| {
            points
                .iter()
                .map(|&p| (p - centre).dot(axis).abs())
                .fold(0.0, f64::max)
        };
        let half = (extent(right) / area.width).max(extent(up) / area.height) * 2.0;
        let pixel = (half * 1.05).max(1e-300);
        let depth = points.iter().fold((0.0, 0.0), |(lo, hi): (f64, f64), &p| {
            let d = (p - centre).dot(toward_viewer);
            (lo.min(d), hi.max(d))
        });
        Camera {
            right,
            up,
            toward_viewer,
            centre,
            pixel,
            depth,
            area,
        }
    }

    /// Pixel coordinates (x right, y down, from the canvas's top-left corner) and depth in
    /// [0, 1], 0 nearest the viewer.
    pub fn project(&self, p: DVec3) -> (f64, f64, f64) {
        let d = p - self.centre;
        let x = self.area.x + 0.5 * self.area.width + d.dot(self.right) / self.pixel;
        let y = self.area.y + 0.5 * self.area.height - d.dot(self.up) / self.pixel;
        let (near, far) = (self.depth.1, self.depth.0);
        let span = (near - far).max(1e-300);
        let z = ((near - d.dot(self.toward_viewer)) / span).clamp(0.0, 1.0);
        (x, y, z)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fitted_surface_fills_the_area_and_the_nearest_point_has_depth_zero() {
        let points = [DVec3::new(0.0, 0.0, 0.0), DVec3::new(10.0, 5.0, -20.0)];
        let area = Area {
            x: 10.0,
            y: 20.0,
            width: 200.0,
            height: 100.0,
        };
        let cam = Camera::fit(View::Lateral, &points, area);
        // Lateral: e₁ up, e₃ to the right... or left; either way inside the area.
        for p in points {
            let (x, y, z) = cam.project(p);
            assert!(
                (10.0..=210.0).contains(&x) && (20.0..=120.0).contains(&y),
                "{x} {y}"
            );
            assert!((0.0..=1.0).contains(&z));
        }
        let (_, _, near) = cam.project(DVec3::new(0.0, 5.0, 0.0));
        assert_eq!(near, 0.0);
        let (_, y_top, _) = cam.project(DVec3::new(10.0, 0.0, -10.0));
        let (_, y_bottom, _) = cam.project(DVec3::new(0.0, 0.0, -10.0));
        assert!(y_top < y_bottom, "e₁ points up on screen");
    }
}
