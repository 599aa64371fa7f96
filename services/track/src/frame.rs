//! Frames, and the stream they come in: YUV4MPEG2 (`.y4m`), the plain
//! uncompressed video that ffmpeg and GStreamer read from any camera (V4L2,
//! GigE, a file) and write to a pipe:
//!
//! ```text
//! ffmpeg -f v4l2 -video_size 1280x720 -i /dev/video0 -pix_fmt yuv444p -f yuv4mpegpipe - | shoal track ...
//! ```
//!
//! A V4L2 camera giving uncompressed YUV is also read directly
//! ([`crate::v4l2`]); the pipe takes every other camera ffmpeg knows (MJPEG
//! webcams, GigE, GStreamer sources) and a recorded video, and is the path the
//! tests drive. 4:4:4 and 4:2:0 chroma are read (4:2:0 halves the chroma
//! resolution the markers are found in).
//!
//! A frame may carry the time it was taken as a Y4M frame parameter
//! `XSHOAL_T=<UNIX seconds>` (the synthetic camera writes it; ffmpeg does not,
//! and then the time a frame is read is its time).

use std::io::{Read, Write};

/// One frame: 8-bit Y, U, V planes; U and V at full resolution
/// (`chroma_shift` 0) or halved both ways (1: 4:2:0).
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub width: usize,
    pub height: usize,
    pub y: Vec<u8>,
    pub u: Vec<u8>,
    pub v: Vec<u8>,
    pub chroma_shift: u32,
    /// When it was taken (UNIX seconds), if the source said.
    pub t_s: Option<f64>,
}

impl Frame {
    /// Chroma plane width and height.
    pub fn chroma_size(&self) -> (usize, usize) {
        let s = self.chroma_shift;
        (self.width.div_ceil(1 << s), self.height.div_ceil(1 << s))
    }

    /// A 4:4:4 frame from interleaved sRGB pixels.
    pub fn from_rgb(width: usize, height: usize, rgb: &[[f32; 3]], t_s: Option<f64>) -> Frame {
        let n = width * height;
        let (mut y, mut u, mut v) = (
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        );
        for p in rgb.iter().take(n) {
            let [a, b, c] = rgb_to_yuv([f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]);
            y.push(a.round().clamp(0.0, 255.0) as u8);
            u.push(b.round().clamp(0.0, 255.0) as u8);
            v.push(c.round().clamp(0.0, 255.0) as u8);
        }
        Frame {
            width,
            height,
            y,
            u,
            v,
            chroma_shift: 0,
            t_s,
        }
    }
}

impl Frame {
    /// The same frame with its chroma halved both ways (4:2:0, as most
    /// cameras and ffmpeg's default `yuv420p` deliver it): each chroma
    /// sample the mean of its 2 x 2 block.
    pub fn to_420(&self) -> Frame {
        if self.chroma_shift == 1 {
            return self.clone();
        }
        let (cw, ch) = (self.width.div_ceil(2), self.height.div_ceil(2));
        let half = |plane: &[u8]| {
            let mut out = Vec::with_capacity(cw * ch);
            for y in 0..ch {
                for x in 0..cw {
                    let mut sum = 0u32;
                    let mut n = 0u32;
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let (xx, yy) = (2 * x + dx, 2 * y + dy);
                        if xx < self.width && yy < self.height {
                            sum += u32::from(plane[yy * self.width + xx]);
                            n += 1;
                        }
                    }
                    out.push(((sum + n / 2) / n) as u8);
                }
            }
            out
        };
        Frame {
            u: half(&self.u),
            v: half(&self.v),
            chroma_shift: 1,
            ..self.clone()
        }
    }
}

impl Frame {
    /// The frame as a 24-bit BMP (what a browser shows with no decoder of
    /// ours: the dashboard's still for clicking calibration points). BT.601
    /// full range back to RGB; 4:2:0 chroma taken from its 2 x 2 block.
    pub fn to_bmp(&self) -> Vec<u8> {
        let (w, h) = (self.width, self.height);
        let row = (3 * w).div_ceil(4) * 4;
        let size = 54 + row * h;
        let mut out = Vec::with_capacity(size);
        let le32 = |out: &mut Vec<u8>, v: u32| out.extend_from_slice(&v.to_le_bytes());
        out.extend_from_slice(b"BM");
        le32(&mut out, size as u32);
        le32(&mut out, 0);
        le32(&mut out, 54);
        le32(&mut out, 40);
        le32(&mut out, w as u32);
        le32(&mut out, h as u32);
        out.extend_from_slice(&1u16.to_le_bytes());
        out.extend_from_slice(&24u16.to_le_bytes());
        for v in [0u32, (row * h) as u32, 2835, 2835, 0, 0] {
            le32(&mut out, v);
        }
        let (cw, _) = self.chroma_size();
        let s = self.chroma_shift;
        // Bottom-up rows, BGR.
        for y in (0..h).rev() {
            let start = out.len();
            for x in 0..w {
                // A frame with short planes (never one the reader made)
                // shows grey there rather than panic.
                let at = |plane: &[u8], i: usize| f32::from(plane.get(i).copied().unwrap_or(128));
                let yy = at(&self.y, y * w + x);
                let c = (y >> s) * cw + (x >> s);
                let u = at(&self.u, c) - 128.0;
                let v = at(&self.v, c) - 128.0;
                let r = yy + 1.402 * v;
                let g = yy - 0.344_136 * u - 0.714_136 * v;
                let b = yy + 1.772 * u;
                for ch in [b, g, r] {
                    out.push(ch.round().clamp(0.0, 255.0) as u8);
                }
            }
            out.resize(start + row, 0);
        }
        out
    }
}

/// BT.601 full-range RGB (0..255) to YUV (U and V about 128): JPEG's, and
/// what ffmpeg's `yuvj444p` holds.
pub fn rgb_to_yuv([r, g, b]: [f64; 3]) -> [f64; 3] {
    [
        0.299 * r + 0.587 * g + 0.114 * b,
        128.0 - 0.168_736 * r - 0.331_264 * g + 0.5 * b,
        128.0 + 0.5 * r - 0.418_688 * g - 0.081_312 * b,
    ]
}

/// Why a stream of frames cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum StreamError {
    #[error("not a YUV4MPEG2 stream: {0}")]
    NotY4m(String),
    #[error("the stream's pixels are {0}: shoal track reads 8-bit 4:4:4 or 4:2:0 (ffmpeg -pix_fmt yuv444p)")]
    Format(String),
    #[error("reading a frame: {0}")]
    Io(String),
}

/// Frames from a YUV4MPEG2 stream (a file, a FIFO, a pipe).
pub struct FrameReader<R: Read> {
    decoder: y4m::Decoder<R>,
    shift: u32,
}

impl<R: Read> FrameReader<R> {
    pub fn new(reader: R) -> Result<Self, StreamError> {
        let decoder =
            y4m::Decoder::new(reader).map_err(|e| StreamError::NotY4m(format!("{e:?}")))?;
        let shift = match decoder.get_colorspace() {
            y4m::Colorspace::C444 => 0,
            y4m::Colorspace::C420
            | y4m::Colorspace::C420jpeg
            | y4m::Colorspace::C420paldv
            | y4m::Colorspace::C420mpeg2 => 1,
            other => return Err(StreamError::Format(format!("{other:?}"))),
        };
        Ok(Self { decoder, shift })
    }

    pub fn size(&self) -> (usize, usize) {
        (self.decoder.get_width(), self.decoder.get_height())
    }

    /// The stream's frame rate (frames per second), as its header says.
    pub fn rate_hz(&self) -> f64 {
        let r = self.decoder.get_framerate();
        if r.den == 0 {
            0.0
        } else {
            r.num as f64 / r.den as f64
        }
    }

    /// The next frame; None at the end of the stream.
    pub fn next_frame(&mut self) -> Result<Option<Frame>, StreamError> {
        let (width, height) = self.size();
        let shift = self.shift;
        match self.decoder.read_frame() {
            Ok(f) => Ok(Some(Frame {
                width,
                height,
                y: f.get_y_plane().to_vec(),
                u: f.get_u_plane().to_vec(),
                v: f.get_v_plane().to_vec(),
                chroma_shift: shift,
                t_s: f.get_raw_params().and_then(frame_time),
            })),
            Err(y4m::Error::EOF) => Ok(None),
            Err(e) => Err(StreamError::Io(format!("{e:?}"))),
        }
    }
}

/// `XSHOAL_T=<seconds>` among a frame's parameters.
fn frame_time(params: &[u8]) -> Option<f64> {
    std::str::from_utf8(params)
        .ok()?
        .split(' ')
        .find_map(|p| p.strip_prefix("XSHOAL_T="))
        .and_then(|v| v.parse::<f64>().ok())
        .filter(|t| t.is_finite())
}

/// Frames to a YUV4MPEG2 stream, 4:4:4, each with its time.
pub struct FrameWriter<W: Write> {
    encoder: y4m::Encoder<W>,
}

impl<W: Write> FrameWriter<W> {
    pub fn new(writer: W, width: usize, height: usize, rate_hz: u32) -> Result<Self, StreamError> {
        let encoder = y4m::encode(width, height, y4m::Ratio::new(rate_hz.max(1) as usize, 1))
            .with_colorspace(y4m::Colorspace::C444)
            .write_header(writer)
            .map_err(|e| StreamError::Io(format!("{e:?}")))?;
        Ok(Self { encoder })
    }

    pub fn write(&mut self, frame: &Frame) -> Result<(), StreamError> {
        let params = frame.t_s.map(|t| format!("XSHOAL_T={t:.6}").into_bytes());
        let f = y4m::Frame::new([&frame.y, &frame.u, &frame.v], params);
        self.encoder
            .write_frame(&f)
            .map_err(|e| StreamError::Io(format!("{e:?}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_and_their_times_round_trip_through_y4m() {
        let rgb: Vec<[f32; 3]> = (0..64 * 32)
            .map(|i| [(i % 256) as f32, 100.0, 200.0])
            .collect();
        let a = Frame::from_rgb(64, 32, &rgb, Some(1_765_000_000.25));
        let b = Frame {
            t_s: None,
            ..a.clone()
        };
        let mut bytes = Vec::new();
        {
            let mut w = FrameWriter::new(&mut bytes, 64, 32, 30).unwrap();
            w.write(&a).unwrap();
            w.write(&b).unwrap();
        }
        let mut r = FrameReader::new(bytes.as_slice()).unwrap();
        assert_eq!(r.size(), (64, 32));
        assert_eq!(r.rate_hz(), 30.0);
        assert_eq!(r.next_frame().unwrap().unwrap(), a);
        assert_eq!(r.next_frame().unwrap().unwrap(), b);
        assert!(r.next_frame().unwrap().is_none());
        // A still for the browser: a BMP of the right size, colours kept.
        let bmp = a.to_bmp();
        assert_eq!(&bmp[..2], b"BM");
        assert_eq!(bmp.len(), 54 + 64 * 3 * 32);
        // Bottom-up: the first pixel written is the last row's first, i = 31 * 64.
        let px = 31 * 64;
        let (b, g, r) = (bmp[54], bmp[55], bmp[56]);
        let want = [(px % 256) as i32, 100, 200];
        for (got, want) in [r, g, b].iter().zip(want) {
            assert!(
                (i32::from(*got) - want).abs() <= 2,
                "{:?} vs {want:?}",
                (r, g, b)
            );
        }
        // Garbage is named, not a panic.
        assert!(matches!(
            FrameReader::new(&b"GIF89a"[..]),
            Err(StreamError::NotY4m(_))
        ));
        let cut = &bytes[..bytes.len() - 10];
        let mut r = FrameReader::new(cut).unwrap();
        r.next_frame().unwrap();
        // A frame cut short (a camera pipe killed mid-frame) ends the
        // stream: the y4m crate reads it as the end, not as an error.
        assert!(r.next_frame().unwrap().is_none());
    }
}
