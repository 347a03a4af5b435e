//! The CPU rasteriser: per triangle, an edge-function scan of the pixels it covers, a depth
//! test, and per pixel the interpolated normal and value shaded and coloured as the fragment
//! shader does, at `SUPERSAMPLE` times the resolution and box-filtered down.
//! Triangles are drawn in order and a tie in depth keeps the first, so a picture is the same
//! every time.

use super::camera::{Camera, light, shade};
use super::colour::{Table, colour_at, normalised};
use super::{Image, Picture, SUPERSAMPLE, Surface};
use glam::DVec3;

pub fn draw(surface: &Surface, camera: &Camera, lut: &Table, picture: &Picture) -> Image {
    let s = SUPERSAMPLE as f64;
    let (w, h) = (picture.size * SUPERSAMPLE, picture.size * SUPERSAMPLE);
    let mut depth = vec![f64::INFINITY; (w * h) as usize];
    let mut rgb = vec![[1.0f32; 3]; (w * h) as usize];
    let l = light(camera);
    let projected: Vec<(f64, f64, f64)> = surface
        .positions
        .iter()
        .map(|&p| {
            let (x, y, z) = camera.project(p);
            (x * s, y * s, z)
        })
        .collect();
    for t in &surface.triangles {
        let [a, b, c] = t.map(|i| projected[i as usize]);
        let area = (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0);
        if area == 0.0 {
            continue;
        }
        let x0 = a.0.min(b.0).min(c.0).floor().max(0.0) as u32;
        let x1 = (a.0.max(b.0).max(c.0).ceil() as u32).min(w - 1);
        let y0 = a.1.min(b.1).min(c.1).floor().max(0.0) as u32;
        let y1 = (a.1.max(b.1).max(c.1).ceil() as u32).min(h - 1);
        for py in y0..=y1 {
            for px in x0..=x1 {
                // Pixel centres, barycentric weights by signed areas.
                let (x, y) = (px as f64 + 0.5, py as f64 + 0.5);
                let wa = ((b.0 - x) * (c.1 - y) - (b.1 - y) * (c.0 - x)) / area;
                let wb = ((c.0 - x) * (a.1 - y) - (c.1 - y) * (a.0 - x)) / area;
                let wc = 1.0 - wa - wb;
                if wa < 0.0 || wb < 0.0 || wc < 0.0 {
                    continue;
                }
                let z = wa * a.2 + wb * b.2 + wc * c.2;
                let k = (py * w + px) as usize;
                if z >= depth[k] {
                    continue;
                }
                depth[k] = z;
                let [ia, ib, ic] = t.map(|i| i as usize);
                let n: DVec3 =
                    wa * surface.normals[ia] + wb * surface.normals[ib] + wc * surface.normals[ic];
                let v = wa * surface.values[ia] + wb * surface.values[ib] + wc * surface.values[ic];
                let colour = colour_at(lut, normalised(v, picture.range));
                let light = shade(n, l) as f32;
                rgb[k] = colour.map(|c| c * light);
            }
        }
    }
    let bytes: Vec<u8> = rgb
        .iter()
        .flat_map(|c| c.map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8))
        .collect();
    super::downsample(&bytes, 3 * w as usize, 3, picture.size, SUPERSAMPLE)
}
