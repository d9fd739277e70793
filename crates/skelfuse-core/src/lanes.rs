//! Frames as SIMD lanes: the values of up to N frames side by side, value-major.
//!
//! A *tile* holds V values (e.g. the `K*J*3` world coordinates of a frame) for up to N frames as
//! `[V]` rows of `[f32; N]`: row i is value i of every frame in the tile, lane l is frame l. A
//! computation that does the same arithmetic on every frame loops over the lanes of contiguous rows,
//! and the compiler turns that loop into vector instructions, where the same computation one frame
//! at a time picks single values by index and stays scalar (the tree walk of [`crate::normalize`],
//! the view-pair distances of [`crate::mirror`]).
//!
//! The steps that work on tiles are generic over N, and one frame is the tile with N = 1, whose
//! rows are exactly the flat per-frame layout ([`rows`], [`rows_mut`]): one implementation serves
//! `fuse()` on one frame and `fuse_batch()` on [`LANES`] frames at a time, with the same
//! arithmetic lane by lane (bit for bit).

/// Frames per tile in batches: two SSE vectors per row (measured: 8 and 4 equally fast, 16 slower
/// as two tiles of 16 frames no longer sit in L1 beside the rest).
pub const LANES: usize = 8;

/// One frame's flat values `[V]` as a one-lane tile `[V]` rows (the same memory).
#[inline]
pub fn rows(frame: &[f32]) -> &[[f32; 1]] {
    frame.as_chunks::<1>().0
}

/// [`rows`], mutable.
#[inline]
pub fn rows_mut(frame: &mut [f32]) -> &mut [[f32; 1]] {
    frame.as_chunks_mut::<1>().0
}

/// Write one frame's values `frame` `[V]` into lane `lane` of `tile` `[V]` rows.
#[inline]
pub fn put<const N: usize>(frame: &[f32], lane: usize, tile: &mut [[f32; N]]) {
    for (row, &v) in tile.iter_mut().zip(frame) {
        row[lane] = v;
    }
}

/// Point `index` (rows `3*index .. 3*index + 3`) of lane `lane` of `tile`.
#[inline]
pub fn point<const N: usize>(tile: &[[f32; N]], index: usize, lane: usize) -> [f32; 3] {
    let [x, y, z] = &tile.as_chunks::<3>().0[index];
    [x[lane], y[lane], z[lane]]
}

/// The points `[P]` of lane `lane` of `tile` `[P*3]` rows (xyz of each point in consecutive rows).
#[inline]
pub fn points<const N: usize>(tile: &[[f32; N]], lane: usize) -> impl Iterator<Item = [f32; 3]> + '_ {
    let (rows, _) = tile.as_chunks::<3>();
    rows.iter().map(move |[x, y, z]| [x[lane], y[lane], z[lane]])
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;

    #[test]
    fn put_then_read_is_the_frame() {
        let mut tile = vec![[0.0; LANES]; 6];
        put(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 5, &mut tile);
        put(&[7.0, 8.0, 9.0], 6, &mut tile);
        assert_eq!(tile[1][5], 2.0);
        assert_eq!(point(&tile, 1, 5), [4.0, 5.0, 6.0]);
        assert_eq!(point(&tile, 0, 6), [7.0, 8.0, 9.0]);
        assert_eq!(points(&tile, 5).collect::<Vec<_>>(), vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        let flat = [1.0, 2.0, 3.0];
        assert_eq!(point(rows(&flat), 0, 0), flat);
    }
}
