//! Floorplan bitmaps turned into a few axis-aligned boxes.
//!
//! Occupied pixels are merged greedily: maximal runs per row, then runs with the same columns in
//! consecutive rows become one rectangle. The rectangles cover exactly the occupied pixels and do
//! not overlap; a cave-like 500 x 500 image gives a few thousand boxes instead of 250,000.

use super::shapes::Obstacle;
use crate::error::{finite, positive, CoreError, CoreResult};

/// A rectangle of pixels: columns `col..col + width`, rows `row..row + height` (row 0 = top).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelRect {
    /// First column.
    pub col: usize,
    /// First (top) row.
    pub row: usize,
    /// Number of columns (>= 1).
    pub width: usize,
    /// Number of rows (>= 1).
    pub height: usize,
}

/// Which part of the image is stretched onto the placement rectangle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BitmapFit {
    /// The bounding box of the occupied pixels (Stage's rule: empty margins are cropped).
    #[default]
    OccupiedBounds,
    /// The whole image, margins included.
    WholeImage,
}

/// Where a bitmap goes in the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BitmapPlacement {
    /// World position of the centre of the fitted pixel rectangle (metres).
    pub center: [f64; 2],
    /// World size `[sx, sy]` the fitted pixel rectangle is stretched to (metres, > 0).
    pub size: [f64; 2],
    /// What is fitted.
    pub fit: BitmapFit,
}

/// Merges the occupied pixels of a row-major `width x height` grid (row 0 = top) into
/// non-overlapping rectangles, sorted by row then column.
pub fn bitmap_rects(occupied: &[bool], width: usize, height: usize) -> CoreResult<Vec<PixelRect>> {
    if occupied.len() != width.saturating_mul(height) {
        return Err(CoreError::invalid(
            "world.bitmap",
            format!("{} pixels given for a {width} x {height} image", occupied.len()),
        ));
    }
    let mut done = Vec::new();
    let mut open: Vec<PixelRect> = Vec::new();
    let mut next: Vec<PixelRect> = Vec::new();
    for row in 0..=height {
        next.clear();
        let mut oi = 0;
        let line = if row < height { &occupied[row * width..(row + 1) * width] } else { &[] };
        let mut col = 0;
        while col < line.len() {
            if !line[col] {
                col += 1;
                continue;
            }
            let start = col;
            while col < line.len() && line[col] {
                col += 1;
            }
            let w = col - start;
            // Open rectangles are sorted by column: those left of this run can no longer grow.
            while oi < open.len() && open[oi].col < start {
                done.push(open[oi]);
                oi += 1;
            }
            if oi < open.len() && open[oi].col == start && open[oi].width == w {
                next.push(PixelRect { height: open[oi].height + 1, ..open[oi] });
                oi += 1;
            } else {
                next.push(PixelRect { col: start, row, width: w, height: 1 });
            }
        }
        done.extend_from_slice(&open[oi..]);
        std::mem::swap(&mut open, &mut next);
    }
    done.sort_unstable_by_key(|r| (r.row, r.col));
    Ok(done)
}

/// The occupied pixels as axis-aligned box obstacles placed by `placement`; an image with no
/// occupied pixel gives no obstacle.
pub fn bitmap_obstacles(
    occupied: &[bool],
    width: usize,
    height: usize,
    placement: &BitmapPlacement,
) -> CoreResult<Vec<Obstacle>> {
    let [cx, cy] = placement.center;
    finite("world.bitmap.center", cx)?;
    finite("world.bitmap.center", cy)?;
    let [sx, sy] = placement.size;
    positive("world.bitmap.size", sx)?;
    positive("world.bitmap.size", sy)?;
    let rects = bitmap_rects(occupied, width, height)?;
    let Some(first) = rects.first() else {
        return Ok(Vec::new());
    };
    let (c0, r0, fw, fh) = match placement.fit {
        BitmapFit::WholeImage => (0, 0, width, height),
        BitmapFit::OccupiedBounds => {
            let init = (first.col, first.row, first.col + first.width, first.row + first.height);
            let (c0, r0, c1, r1) = rects.iter().fold(init, |(c0, r0, c1, r1), r| {
                (c0.min(r.col), r0.min(r.row), c1.max(r.col + r.width), r1.max(r.row + r.height))
            });
            (c0, r0, c1 - c0, r1 - r0)
        }
    };
    let (px, py) = (sx / fw as f64, sy / fh as f64);
    // Edges from whole pixel indices, so neighbouring boxes share edges bit for bit.
    let x = |col: usize| cx - 0.5 * sx + (col as f64 - c0 as f64) * px;
    let y = |row: usize| cy + 0.5 * sy - (row as f64 - r0 as f64) * py;
    Ok(rects
        .iter()
        .map(|r| Obstacle::rect(x(r.col), y(r.row + r.height), x(r.col + r.width), y(r.row)))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::math::V2;

    /// A cave-like image: smooth waves thresholded, plus a frame.
    fn cave(w: usize, h: usize) -> Vec<bool> {
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64 / w as f64, (i / w) as f64 / h as f64);
                let v = (x * 17.0).sin() * (y * 13.0).cos() + 0.6 * (x * 7.0 + y * 11.0).sin();
                v > 0.55 || i % w < 3 || i / w < 3 || i % w >= w - 3 || i / w >= h - 3
            })
            .collect()
    }

    fn check_exact_cover(img: &[bool], w: usize, h: usize, rects: &[PixelRect]) {
        let mut count = vec![0u32; w * h];
        for r in rects {
            assert!(r.width >= 1 && r.height >= 1 && r.col + r.width <= w && r.row + r.height <= h);
            for row in r.row..r.row + r.height {
                for col in r.col..r.col + r.width {
                    count[row * w + col] += 1;
                }
            }
        }
        for i in 0..w * h {
            assert_eq!(count[i], img[i] as u32, "pixel {i}: covered {} times", count[i]);
        }
        let area: usize = rects.iter().map(|r| r.width * r.height).sum();
        assert_eq!(area, img.iter().filter(|&&b| b).count());
    }

    #[test]
    fn world_bitmap_rects_cover_exactly() {
        let mut seed = 0x1234_5678_u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 33) as u32
        };
        for (w, h) in [(1, 1), (7, 3), (40, 25), (64, 64)] {
            let img: Vec<bool> = (0..w * h).map(|_| rnd() % 3 == 0).collect();
            check_exact_cover(&img, w, h, &bitmap_rects(&img, w, h).unwrap());
        }
        let (w, h) = (500, 500);
        let img = cave(w, h);
        let rects = bitmap_rects(&img, w, h).unwrap();
        check_exact_cover(&img, w, h, &rects);
        let pixels = img.iter().filter(|&&b| b).count();
        assert!(rects.len() < 5000, "{} rects for {pixels} pixels", rects.len());
        // A solid block is one rectangle.
        assert_eq!(
            bitmap_rects(&[true; 12], 4, 3).unwrap(),
            vec![PixelRect { col: 0, row: 0, width: 4, height: 3 }]
        );
        assert!(bitmap_rects(&[false; 12], 4, 3).unwrap().is_empty());
    }

    #[test]
    fn world_bitmap_mapping_matches_pixel_centres() {
        let (w, h) = (60, 40);
        let mut img = cave(w, h);
        // Empty margins so that the two fits differ.
        for (i, px) in img.iter_mut().enumerate() {
            if i % w < 5 || i / w >= h - 2 {
                *px = false;
            }
        }
        for fit in [BitmapFit::OccupiedBounds, BitmapFit::WholeImage] {
            let placement = BitmapPlacement { center: [1.0, -2.0], size: [16.0, 12.0], fit };
            let obs = bitmap_obstacles(&img, w, h, &placement).unwrap();
            let prims: Vec<_> = obs.iter().flat_map(|o| o.primitives("o").unwrap()).collect();
            let (c0, r0, fw, fh) = match fit {
                BitmapFit::WholeImage => (0, 0, w, h),
                BitmapFit::OccupiedBounds => (5, 0, w - 5, h - 2),
            };
            let (px, py) = (16.0 / fw as f64, 12.0 / fh as f64);
            for row in 0..h {
                for col in 0..w {
                    let x = 1.0 - 8.0 + (col as f64 - c0 as f64 + 0.5) * px;
                    let y = -2.0 + 6.0 - (row as f64 - r0 as f64 + 0.5) * py;
                    let inside = prims.iter().any(|p| p.contains_point(V2::new(x, y)));
                    assert_eq!(inside, img[row * w + col], "{fit:?} pixel ({col}, {row})");
                }
            }
            // The occupied bounding box spans exactly the requested rectangle for Stage's fit.
            if fit == BitmapFit::OccupiedBounds {
                let (lo, hi) =
                    prims.iter().map(|p| p.bounds()).fold(
                        (V2::repeat(f64::INFINITY), V2::repeat(f64::NEG_INFINITY)),
                        |(lo, hi), (a, b)| (lo.inf(&a), hi.sup(&b)),
                    );
                assert!((lo - V2::new(-7.0, -8.0)).norm() < 1e-12 && (hi - V2::new(9.0, 4.0)).norm() < 1e-12);
            }
        }
    }

    #[test]
    fn world_bitmap_validation_names_fields() {
        let p = BitmapPlacement { center: [0.0, 0.0], size: [1.0, 0.0], fit: BitmapFit::WholeImage };
        let field = |e: CoreError| match e {
            CoreError::Invalid { field, .. } => field,
            e => panic!("{e:?}"),
        };
        assert_eq!(field(bitmap_obstacles(&[true; 4], 2, 2, &p).unwrap_err()), "world.bitmap.size");
        let p = BitmapPlacement { center: [f64::NAN, 0.0], size: [1.0, 1.0], ..p };
        assert_eq!(field(bitmap_obstacles(&[true; 4], 2, 2, &p).unwrap_err()), "world.bitmap.center");
        let p = BitmapPlacement { center: [0.0, 0.0], ..p };
        assert_eq!(field(bitmap_obstacles(&[true; 3], 2, 2, &p).unwrap_err()), "world.bitmap");
    }
}
