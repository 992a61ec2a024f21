//! The run's pictures, drawn by the library's own renderer ([`crate::render`]).

use rayon::prelude::*;

use super::PipelineOptions;
use super::figures::PictureFigures;
use super::report::StageReport;
use crate::displacement::image::DisplacementImage;
use crate::error::Result;
use crate::mesh::Mesh;
use crate::progress::Progress;
use crate::render::{Image, View, draw_legend, heat_colour, heat_colours, render};
use crate::skin::{Clip, LayeredModel};
use crate::spatial::TriangleBvh;

pub(crate) struct Subjects<'a> {
    pub scan: &'a Mesh,
    pub control: &'a Mesh,
    /// The model rebuilt at the top level and the map; None without a displacement layer.
    pub level: Option<&'a Mesh>,
    pub level_number: u32,
    pub map: Option<&'a DisplacementImage>,
    pub layered: &'a LayeredModel,
    pub clip: &'a Clip,
    /// The frame where the detail stretches most, pictured as `worst_frame.png`.
    pub worst_frame: Option<usize>,
}

/// Distance from every vertex of `from` to the surface of `to`.
pub(crate) fn vertex_distances(from: &Mesh, to: &Mesh) -> Vec<f64> {
    let bvh = TriangleBvh::from_mesh(to);
    from.positions()
        .par_iter()
        .map(|p| bvh.closest_point(p.as_dvec3()).map_or(f64::INFINITY, |q| q.distance()))
        .collect()
}

/// The value at fraction `q` of the sorted finite values (0 for none).
fn quantile(values: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// The displacement map as heat colours (white outside the charts), sampled down to at most
/// `side` pixels, with a legend. The ramp spans the 0.5th to 99.5th percentile of the values so
/// a few extreme texels do not flatten the rest.
fn map_picture(map: &DisplacementImage, side: u32) -> Image {
    let s = side.min(map.width.max(map.height)).max(1);
    let used: Vec<f64> = map.values.iter().filter(|v| **v != 0.0).map(|&v| v as f64).collect();
    let (min, max) = (quantile(&used, 0.005), quantile(&used, 0.995));
    let mut image = Image::new(s + legend_width(s), s, [255, 255, 255]);
    for y in 0..s {
        for x in 0..s {
            let mx = ((x as f64 + 0.5) * map.width as f64 / s as f64) as usize;
            let my = ((y as f64 + 0.5) * map.height as f64 / s as f64) as usize;
            let v = map.values
                [my.min(map.height as usize - 1) * map.width as usize + mx.min(map.width as usize - 1)];
            if v != 0.0 {
                let t = if max > min { (v as f64 - min) / (max - min) } else { 0.0 };
                image.pixels[(y * image.width + x) as usize] = heat_colour(t);
            }
        }
    }
    draw_legend(&mut image, min, max, "D ALONG THE NORMAL (SCAN UNITS)");
    image
}

/// Room for [`draw_legend`] beside a picture `height` pixels high.
fn legend_width(height: u32) -> u32 {
    let scale = (height / 160).max(1);
    (12 + 8 + 28 + 12) * scale
}

pub(crate) fn draw(
    s: &Subjects,
    options: &PipelineOptions,
    save: &mut dyn FnMut(&str, &Image) -> Result<()>,
    r: &mut StageReport,
    p: &dyn Progress,
) -> Result<()> {
    let size = options.picture_size;
    // The default camera (a three-quarter front view for +y up) turned to the scan's up.
    let up = glam::DVec3::from(options.up).normalize();
    let turn = glam::DQuat::from_rotation_arc(glam::DVec3::Y, up);
    let d = View::default();
    let view = View { direction: turn * d.direction, up, ..d };
    save("pictures/scan.png", &render(s.scan, None, &view, size, size)?)?;
    save("pictures/control.png", &render(s.control, None, &view, size, size)?)?;
    if let Some(level) = s.level {
        let level_name = format!("pictures/level{}.png", s.level_number);
        save(&level_name, &render(level, None, &view, size, size)?)?;
    }
    let _ = p.report(0.3);

    // The error heat map: each scan vertex's distance to the rebuilt level-L surface (the
    // control without a displacement layer); the ramp tops out at the 99th percentile so a few
    // outliers do not wash the picture out.
    let distances = vertex_distances(s.scan, s.level.unwrap_or(s.control));
    let top = quantile(&distances, 0.99);
    let colours = heat_colours(&distances, 0.0, top);
    let mut error = render(s.scan, Some(&colours), &view, size + legend_width(size), size)?;
    draw_legend(&mut error, 0.0, top, "DISTANCE TO MODEL (SCAN UNITS)");
    save("pictures/error.png", &error)?;
    let error_max = distances.iter().copied().fold(0.0, f64::max);
    let _ = p.report(0.5);

    if let Some(map) = s.map {
        save("pictures/displacement.png", &map_picture(map, size))?;
    }
    let frames = s.clip.frames.len();
    let count = options.animation_pictures.min(frames);
    let posed_mesh = |f: usize| -> Result<Mesh> {
        let posed = s.layered.frame(&s.clip.frames[f])?;
        Ok(match (&posed.detail, &s.layered.detail) {
            (Some(points), Some(d)) => Mesh::from_valid_parts(points.clone(), d.triangles().to_vec()),
            _ => Mesh::from_valid_parts(posed.control, s.layered.control.triangles().to_vec()),
        })
    };
    for k in 0..count {
        let mesh = posed_mesh(k * frames / count)?;
        save(&format!("pictures/frame{k}.png"), &render(&mesh, None, &view, size, size)?)?;
        let _ = p.report(0.5 + 0.5 * (k + 1) as f32 / count as f32);
    }
    let worst_frame = s.worst_frame.filter(|&f| f < frames);
    if let Some(f) = worst_frame {
        save("pictures/worst_frame.png", &render(&posed_mesh(f)?, None, &view, size, size)?)?;
    }
    r.put(&PictureFigures { error_p99: top, error_max, worst_frame, animation_frames: count });
    Ok(())
}
