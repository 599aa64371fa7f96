//! Frames straight from a V4L2 camera (`shoal track --input /dev/video0`),
//! through `linuxvideo`: plain ioctls and mmap'd buffers in Rust, so no libv4l
//! and no bindgen/libclang at build time (the `v4l` crate needs one of them).
//!
//! The camera is asked for the calibration's size in the first uncompressed
//! YUV format it offers of YUYV, UYVY (4:2:2, what USB webcams give), NV12 and
//! YU12 (4:2:0); each frame becomes a 4:2:0 [`Frame`] (4:2:2 chroma averaged
//! over row pairs). A camera that gives only MJPEG or RGB is refused with the
//! formats it has: read it through ffmpeg instead (docs/tracking.md). A frame's
//! time is the time its buffer is dequeued (V4L2's own timestamp is on the
//! monotonic clock and `linuxvideo` does not expose it): a frame period late
//! at most, which the estimator's gate absorbs at 30 fps.
//!
//! The conversions ([`frame_from`]) are pure and tested here; opening a
//! device is not (this machine has no camera: see the README's limits).

use crate::frame::Frame;

/// The uncompressed layouts read, in the order they are preferred.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Packing {
    /// 4:2:2, `Y0 U Y1 V` per pixel pair.
    Yuyv,
    /// 4:2:2, `U Y0 V Y1` per pixel pair.
    Uyvy,
    /// 4:2:0, a Y plane then one plane of interleaved `U V`.
    Nv12,
    /// 4:2:0, Y, U and V planes (I420).
    Yu12,
}

impl Packing {
    pub const PREFERRED: [Packing; 4] =
        [Packing::Yuyv, Packing::Uyvy, Packing::Nv12, Packing::Yu12];

    pub fn fourcc(self) -> [u8; 4] {
        match self {
            Packing::Yuyv => *b"YUYV",
            Packing::Uyvy => *b"UYVY",
            Packing::Nv12 => *b"NV12",
            Packing::Yu12 => *b"YU12",
        }
    }

    /// Bytes a frame of this size needs with `stride` bytes per (luma) line.
    pub fn bytes_needed(self, height: usize, stride: usize) -> usize {
        match self {
            Packing::Yuyv | Packing::Uyvy => stride * height,
            // The chroma plane(s) of 4:2:0: half the rows, each half as wide
            // per plane (NV12 interleaves two half-width planes in one stride).
            Packing::Nv12 => stride * height + stride * height.div_ceil(2),
            Packing::Yu12 => stride * height + 2 * stride.div_ceil(2) * height.div_ceil(2),
        }
    }
}

/// One camera buffer to a 4:2:0 frame. `stride`: the buffer's bytes per
/// (luma) line, at least the pixels' width.
pub fn frame_from(
    packing: Packing,
    width: usize,
    height: usize,
    stride: usize,
    data: &[u8],
    t_s: Option<f64>,
) -> Result<Frame, String> {
    let min_stride = match packing {
        Packing::Yuyv | Packing::Uyvy => 2 * width,
        Packing::Nv12 | Packing::Yu12 => width,
    };
    if width == 0 || height == 0 || width % 2 != 0 || stride < min_stride {
        return Err(format!(
            "a {width} x {height} px {} frame with {stride} bytes per line cannot be read",
            String::from_utf8_lossy(&packing.fourcc())
        ));
    }
    let needed = packing.bytes_needed(height, stride);
    if data.len() < needed {
        return Err(format!(
            "the camera's buffer holds {} bytes, a {width} x {height} px {} frame needs {needed}",
            data.len(),
            String::from_utf8_lossy(&packing.fourcc())
        ));
    }
    let (cw, ch) = (width / 2, height.div_ceil(2));
    let mut y = Vec::with_capacity(width * height);
    let (mut u, mut v) = (Vec::with_capacity(cw * ch), Vec::with_capacity(cw * ch));
    match packing {
        Packing::Yuyv | Packing::Uyvy => {
            // Byte offsets of Y0, U, Y1, V in a pixel pair.
            let (y0, u0, y1, v0) = match packing {
                Packing::Yuyv => (0, 1, 2, 3),
                _ => (1, 0, 3, 2),
            };
            for row in 0..height {
                let line = &data[row * stride..row * stride + 2 * width];
                for pair in line.chunks_exact(4) {
                    y.push(pair[y0]);
                    y.push(pair[y1]);
                }
            }
            // Chroma: each 2 x 2 block the mean of its two rows' samples (the
            // last row alone when the height is odd).
            for crow in 0..ch {
                let r0 = 2 * crow;
                let r1 = (r0 + 1).min(height - 1);
                for cx in 0..cw {
                    let at = |r: usize, off: usize| u16::from(data[r * stride + 4 * cx + off]);
                    u.push(((at(r0, u0) + at(r1, u0) + 1) / 2) as u8);
                    v.push(((at(r0, v0) + at(r1, v0) + 1) / 2) as u8);
                }
            }
        }
        Packing::Nv12 => {
            for row in 0..height {
                y.extend_from_slice(&data[row * stride..row * stride + width]);
            }
            let plane = &data[stride * height..];
            for crow in 0..ch {
                let line = &plane[crow * stride..crow * stride + width];
                for uv in line.chunks_exact(2) {
                    u.push(uv[0]);
                    v.push(uv[1]);
                }
            }
        }
        Packing::Yu12 => {
            for row in 0..height {
                y.extend_from_slice(&data[row * stride..row * stride + width]);
            }
            let cstride = stride.div_ceil(2);
            let u_plane = &data[stride * height..];
            let v_plane = &u_plane[cstride * ch..];
            for crow in 0..ch {
                u.extend_from_slice(&u_plane[crow * cstride..crow * cstride + cw]);
                v.extend_from_slice(&v_plane[crow * cstride..crow * cstride + cw]);
            }
        }
    }
    Ok(Frame {
        width,
        height,
        y,
        u,
        v,
        chroma_shift: 1,
        t_s,
    })
}

#[cfg(target_os = "linux")]
pub use device::V4l2Camera;

#[cfg(target_os = "linux")]
mod device {
    use std::path::Path;

    use linuxvideo::format::{PixFormat, PixelFormat};
    use linuxvideo::stream::ReadStream;
    use linuxvideo::{BufType, CapabilityFlags, Device};

    use super::{frame_from, Packing};
    use crate::frame::Frame;

    /// A V4L2 capture device streaming at the calibration's size.
    pub struct V4l2Camera {
        stream: ReadStream,
        packing: Packing,
        width: usize,
        height: usize,
        stride: usize,
    }

    impl V4l2Camera {
        /// Opens `path` and starts it streaming `width` x `height` px.
        pub fn open(path: &Path, width: u32, height: u32) -> Result<V4l2Camera, String> {
            let name = path.display();
            // Opening queries the capabilities: a file that is there but
            // answers no V4L2 ioctl is not a camera.
            let device = Device::open(path).map_err(|e| match e.kind() {
                std::io::ErrorKind::NotFound | std::io::ErrorKind::PermissionDenied => {
                    format!("cannot open {name}: {e}")
                }
                _ => format!("{name} is not a V4L2 device: {e}"),
            })?;
            let caps = device
                .capabilities()
                .map_err(|e| format!("{name} is not a V4L2 device: {e}"))?;
            if !caps
                .device_capabilities()
                .contains(CapabilityFlags::VIDEO_CAPTURE)
            {
                return Err(format!(
                    "{name} cannot capture video (a V4L2 output or metadata node?)"
                ));
            }
            let offered: Vec<PixelFormat> = device
                .formats(BufType::VIDEO_CAPTURE)
                .filter_map(|d| d.ok().map(|d| d.pixel_format()))
                .collect();
            let Some(packing) = Packing::PREFERRED
                .into_iter()
                .find(|p| offered.contains(&PixelFormat::from_fourcc(p.fourcc())))
            else {
                let names: Vec<String> = offered
                    .iter()
                    .map(|f| String::from_utf8_lossy(&f.as_fourcc()).into_owned())
                    .collect();
                return Err(format!(
                    "{name} offers {} and shoal track reads YUYV, UYVY, NV12 or YU12: \
                     read it through ffmpeg (-pix_fmt yuv444p -f yuv4mpegpipe, docs/tracking.md)",
                    if names.is_empty() {
                        "no formats".into()
                    } else {
                        names.join(", ")
                    }
                ));
            };
            let capture = device
                .video_capture(PixFormat::new(
                    width,
                    height,
                    PixelFormat::from_fourcc(packing.fourcc()),
                ))
                .map_err(|e| format!("{name}: cannot set {width} x {height} px: {e}"))?;
            let got = capture.format();
            if (got.width(), got.height()) != (width, height) {
                return Err(format!(
                    "{name} gives {} x {} px in {}, the calibration is for {width} x {height}: \
                     calibrate at a size the camera has",
                    got.width(),
                    got.height(),
                    String::from_utf8_lossy(&packing.fourcc())
                ));
            }
            let stride = got.bytes_per_line() as usize;
            let stream = capture
                .into_stream()
                .map_err(|e| format!("{name}: cannot start streaming: {e}"))?;
            Ok(V4l2Camera {
                stream,
                packing,
                width: width as usize,
                height: height as usize,
                stride,
            })
        }

        pub fn size(&self) -> (usize, usize) {
            (self.width, self.height)
        }

        /// The next frame (blocks until the camera delivers one).
        pub fn next_frame(&mut self) -> Result<Frame, String> {
            let (packing, w, h, stride) = (self.packing, self.width, self.height, self.stride);
            self.stream
                .dequeue(|buf| {
                    if buf.is_error() {
                        return Ok(Err("the camera marked a frame corrupt".to_string()));
                    }
                    Ok(frame_from(
                        packing,
                        w,
                        h,
                        stride,
                        &buf,
                        Some(shoal_proto::now_s()),
                    ))
                })
                .map_err(|e| format!("reading a frame from the camera: {e}"))?
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 4 x 3 px picture (odd height), each pixel's Y, U, V made from its place.
    fn yuv(x: usize, y: usize) -> [u8; 3] {
        [
            (10 * y + x) as u8,
            (100 + 10 * y + x) as u8,
            (200 + 10 * y + x) as u8,
        ]
    }

    #[test]
    fn yuyv_and_uyvy_become_420_with_row_pairs_averaged() {
        let (w, h, stride) = (4, 3, 10); // 2 bytes of padding per line
        for packing in [Packing::Yuyv, Packing::Uyvy] {
            let mut data = vec![0xEE; stride * h];
            for row in 0..h {
                for pair in 0..w / 2 {
                    let (a, b) = (yuv(2 * pair, row), yuv(2 * pair + 1, row));
                    // 4:2:2: the pair's chroma is its left pixel's.
                    let bytes = match packing {
                        Packing::Yuyv => [a[0], a[1], b[0], a[2]],
                        _ => [a[1], a[0], a[2], b[0]],
                    };
                    data[row * stride + 4 * pair..][..4].copy_from_slice(&bytes);
                }
            }
            let f = frame_from(packing, w, h, stride, &data, Some(1.5)).unwrap();
            assert_eq!(
                (f.width, f.height, f.chroma_shift, f.t_s),
                (4, 3, 1, Some(1.5))
            );
            let luma: Vec<u8> = (0..h)
                .flat_map(|r| (0..w).map(move |c| yuv(c, r)[0]))
                .collect();
            assert_eq!(f.y, luma, "{packing:?}");
            // Block (0,0): rows 0 and 1 of column 0: U 100 and 110.
            assert_eq!(f.u, vec![105, 107, 120, 122], "{packing:?}");
            assert_eq!(f.v, vec![205, 207, 220, 222], "{packing:?}");
            assert_eq!(f.chroma_size(), (2, 2));
        }
    }

    #[test]
    fn nv12_and_yu12_planes_are_read_with_their_strides() {
        let (w, h, stride) = (4, 2, 6);
        let mut nv12 = vec![0xEE; Packing::Nv12.bytes_needed(h, stride)];
        let mut yu12 = vec![0xEE; Packing::Yu12.bytes_needed(h, stride)];
        for row in 0..h {
            for col in 0..w {
                nv12[row * stride + col] = yuv(col, row)[0];
                yu12[row * stride + col] = yuv(col, row)[0];
            }
        }
        for cx in 0..2 {
            let [_, u, v] = yuv(2 * cx, 0);
            nv12[stride * h + 2 * cx] = u;
            nv12[stride * h + 2 * cx + 1] = v;
            yu12[stride * h + cx] = u;
            yu12[stride * h + 3 + cx] = v;
        }
        for (packing, data) in [(Packing::Nv12, &nv12), (Packing::Yu12, &yu12)] {
            let f = frame_from(packing, w, h, stride, data, None).unwrap();
            assert_eq!(f.y, vec![0, 1, 2, 3, 10, 11, 12, 13], "{packing:?}");
            assert_eq!(f.u, vec![100, 102], "{packing:?}");
            assert_eq!(f.v, vec![200, 202], "{packing:?}");
        }
    }

    #[test]
    fn a_short_buffer_or_odd_width_is_an_error_that_says_the_sizes() {
        let e = frame_from(Packing::Yuyv, 4, 2, 8, &[0; 15], None).unwrap_err();
        assert!(e.contains("15 bytes") && e.contains("needs 16"), "{e}");
        let e = frame_from(Packing::Nv12, 5, 2, 5, &[0; 100], None).unwrap_err();
        assert!(e.contains("5 x 2"), "{e}");
        let e = frame_from(Packing::Yuyv, 4, 2, 6, &[0; 100], None).unwrap_err();
        assert!(e.contains("6 bytes per line"), "{e}");
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_missing_or_wrong_device_is_named() {
        let e = V4l2Camera::open(std::path::Path::new("/dev/video-none"), 1280, 720)
            .err()
            .unwrap();
        assert!(e.contains("/dev/video-none"), "{e}");
        // A character device that is not a camera.
        let e = V4l2Camera::open(std::path::Path::new("/dev/null"), 1280, 720)
            .err()
            .unwrap();
        assert!(
            e.contains("/dev/null") && e.contains("not a V4L2 device"),
            "{e}"
        );
    }
}
