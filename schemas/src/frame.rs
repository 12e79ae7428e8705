//! Camera frames, made for zero-copy: a fixed 40-byte header and the pixels
//! in place right after it. With the 24-byte envelope in front the pixels
//! start at byte 64 of the message, so they are cache-line aligned in shared
//! memory and a publisher writes them straight into the loaned sample.
//!
//! Header layout (little endian):
//! | offset | size | field |
//! |--------|------|-------|
//! | 0  | 8 | seq |
//! | 8  | 8 | stamp_ns (exposure mid-point, monotonic) |
//! | 16 | 2 | camera ([`CameraId`]) |
//! | 18 | 2 | pixel format ([`PixelFormat`]) |
//! | 20 | 4 | width |
//! | 24 | 4 | height |
//! | 28 | 4 | stride (bytes per row; for JPEG 0) |
//! | 32 | 4 | data_len (bytes of pixel data) |
//! | 36 | 4 | exposure_us |

use crate::DecodeError;
use crate::envelope::ENVELOPE_LEN;

pub const FRAME_HEADER_LEN: usize = 40;
/// Offset of the pixels from the start of the whole message (envelope included).
pub const PIXEL_OFFSET: usize = ENVELOPE_LEN + FRAME_HEADER_LEN;
/// The largest frame the bus is built for: 1920×1080 BGR.
pub const MAX_FRAME_BYTES: usize = 1920 * 1080 * 3;

pub const FRAME_SCHEMA: &str = "vnav.Frame";
pub const FRAME_VERSION: u16 = 1;

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[repr(u16)]
pub enum CameraId {
    Down = 0,
    Front = 1,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[repr(u16)]
pub enum PixelFormat {
    Gray8 = 0,
    Bgr8 = 1,
    Rgb8 = 2,
    /// JPEG bytes: only on a bandwidth-limited link; the receiving bridge
    /// decodes it back to raw pixels before it reaches a local subscriber.
    Jpeg = 3,
}

impl PixelFormat {
    pub fn bytes_per_pixel(self) -> usize {
        match self {
            PixelFormat::Gray8 => 1,
            PixelFormat::Bgr8 | PixelFormat::Rgb8 => 3,
            PixelFormat::Jpeg => 0,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameHeader {
    pub seq: u64,
    pub stamp_ns: u64,
    pub camera: CameraId,
    pub format: PixelFormat,
    pub width: u32,
    pub height: u32,
    pub stride: u32,
    pub data_len: u32,
    pub exposure_us: u32,
}

impl FrameHeader {
    /// A tightly packed raw frame.
    pub fn raw(seq: u64, stamp_ns: u64, camera: CameraId, format: PixelFormat, width: u32, height: u32) -> Self {
        let stride = width * format.bytes_per_pixel() as u32;
        FrameHeader { seq, stamp_ns, camera, format, width, height, stride, data_len: stride * height, exposure_us: 0 }
    }

    pub fn write(&self, out: &mut [u8]) {
        out[0..8].copy_from_slice(&self.seq.to_le_bytes());
        out[8..16].copy_from_slice(&self.stamp_ns.to_le_bytes());
        out[16..18].copy_from_slice(&(self.camera as u16).to_le_bytes());
        out[18..20].copy_from_slice(&(self.format as u16).to_le_bytes());
        out[20..24].copy_from_slice(&self.width.to_le_bytes());
        out[24..28].copy_from_slice(&self.height.to_le_bytes());
        out[28..32].copy_from_slice(&self.stride.to_le_bytes());
        out[32..36].copy_from_slice(&self.data_len.to_le_bytes());
        out[36..40].copy_from_slice(&self.exposure_us.to_le_bytes());
    }

    /// Parses the header and validates it against the payload it came with:
    /// a frame whose sizes do not add up is refused here, so no consumer ever
    /// indexes past its pixels.
    pub fn parse(payload: &[u8]) -> Result<(FrameHeader, &[u8]), DecodeError> {
        if payload.len() < FRAME_HEADER_LEN {
            return Err(DecodeError::Truncated { need: FRAME_HEADER_LEN, got: payload.len() });
        }
        let u32_at = |o: usize| u32::from_le_bytes(payload[o..o + 4].try_into().unwrap());
        let u16_at = |o: usize| u16::from_le_bytes(payload[o..o + 2].try_into().unwrap());
        let camera = match u16_at(16) {
            0 => CameraId::Down,
            1 => CameraId::Front,
            c => return Err(DecodeError::BadFrame(format!("unknown camera id {c}"))),
        };
        let format = match u16_at(18) {
            0 => PixelFormat::Gray8,
            1 => PixelFormat::Bgr8,
            2 => PixelFormat::Rgb8,
            3 => PixelFormat::Jpeg,
            f => return Err(DecodeError::BadFrame(format!("unknown pixel format {f}"))),
        };
        let h = FrameHeader {
            seq: u64::from_le_bytes(payload[0..8].try_into().unwrap()),
            stamp_ns: u64::from_le_bytes(payload[8..16].try_into().unwrap()),
            camera,
            format,
            width: u32_at(20),
            height: u32_at(24),
            stride: u32_at(28),
            data_len: u32_at(32),
            exposure_us: u32_at(36),
        };
        let pixels = &payload[FRAME_HEADER_LEN..];
        if (pixels.len() as u64) < h.data_len as u64 {
            return Err(DecodeError::BadFrame(format!(
                "header says {} bytes of pixels, message holds {}",
                h.data_len,
                pixels.len()
            )));
        }
        if format != PixelFormat::Jpeg {
            let row = h.width as u64 * format.bytes_per_pixel() as u64;
            if (h.stride as u64) < row || h.stride as u64 * h.height as u64 > h.data_len as u64 {
                return Err(DecodeError::BadFrame(format!(
                    "{}x{} {:?} with stride {} does not fit {} bytes",
                    h.width, h.height, format, h.stride, h.data_len
                )));
            }
        }
        Ok((h, &pixels[..h.data_len as usize]))
    }
}

/// Integer luma weights: gray = (r·R + g·G + b·B + 2^(shift−1)) >> shift, with r + g + b =
/// 2^shift, so white stays 255.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LumaWeights {
    pub r: u32,
    pub g: u32,
    pub b: u32,
    pub shift: u32,
}

impl LumaWeights {
    /// BT.601 (0.299, 0.587, 0.114) in 8 fractional bits: 77, 150, 29.
    pub const BT601_Q8: LumaWeights = LumaWeights { r: 77, g: 150, b: 29, shift: 8 };
    /// BT.601 in 15 fractional bits, as OpenCV's `cvtColor(COLOR_BGR2GRAY)` rounds 8-bit
    /// images: 9798, 19235, 3735.
    pub const BT601_Q15: LumaWeights = LumaWeights { r: 9798, g: 19235, b: 3735, shift: 15 };
}

/// Why a frame cannot be turned into gray bytes.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum GrayError {
    /// Only raw colour frames are converted (gray frames are used in place, JPEG needs a decoder).
    #[error("cannot convert {0:?} frames to gray")]
    Format(PixelFormat),
    #[error("colour frame {width}×{height} stride {stride}: {len} bytes")]
    Size { width: usize, height: usize, stride: usize, len: usize },
}

/// A raw BGR or RGB frame (`header`, its `pixels`) to tightly packed 8-bit gray in `out`
/// (resized to width × height), with the integer luma `weights`.
pub fn to_gray(header: &FrameHeader, pixels: &[u8], weights: LumaWeights, out: &mut Vec<u8>) -> Result<(), GrayError> {
    let (w, h, stride) = (header.width as usize, header.height as usize, header.stride as usize);
    let (r, b) = match header.format {
        PixelFormat::Bgr8 => (2, 0),
        PixelFormat::Rgb8 => (0, 2),
        f => return Err(GrayError::Format(f)),
    };
    if stride < 3 * w || (h > 0 && pixels.len() < stride * (h - 1) + 3 * w) {
        return Err(GrayError::Size { width: w, height: h, stride, len: pixels.len() });
    }
    let LumaWeights { r: wr, g: wg, b: wb, shift } = weights;
    let half = 1u32 << (shift - 1);
    out.resize(w * h, 0);
    for y in 0..h {
        let row = &pixels[y * stride..y * stride + 3 * w];
        for (o, p) in out[y * w..(y + 1) * w].iter_mut().zip(row.chunks_exact(3)) {
            *o = ((wr * p[r] as u32 + wg * p[1] as u32 + wb * p[b] as u32 + half) >> shift) as u8;
        }
    }
    Ok(())
}

/// Writes envelope + frame header into the first [`PIXEL_OFFSET`] bytes of a
/// message buffer; the caller writes the pixels after them in place.
pub fn write_frame_prefix(out: &mut [u8], header: &FrameHeader, sent_ns: u64) {
    let env = crate::envelope::Envelope {
        schema_id: crate::envelope::schema_id(FRAME_SCHEMA),
        version: FRAME_VERSION,
        kind: crate::envelope::PayloadKind::Frame,
        payload_len: (FRAME_HEADER_LEN + header.data_len as usize) as u32,
        sent_ns,
    };
    env.write(&mut out[..ENVELOPE_LEN]);
    header.write(&mut out[ENVELOPE_LEN..PIXEL_OFFSET]);
}

/// Decodes a whole frame message (envelope + header + pixels), borrowing the pixels.
pub fn decode_frame(bytes: &[u8]) -> Result<(crate::envelope::Envelope, FrameHeader, &[u8]), DecodeError> {
    let (env, payload) = crate::envelope::Envelope::parse(bytes)?;
    env.expect(FRAME_SCHEMA, FRAME_VERSION)?;
    if env.kind != crate::envelope::PayloadKind::Frame {
        return Err(DecodeError::BadFrame("envelope kind is not a frame".into()));
    }
    let (h, px) = FrameHeader::parse(payload)?;
    Ok((env, h, px))
}

/// Encodes a frame into an owned buffer (for tests, recordings and the link;
/// the local hot path writes in place instead).
pub fn encode_frame(header: &FrameHeader, pixels: &[u8], sent_ns: u64) -> Vec<u8> {
    let mut h = *header;
    h.data_len = pixels.len() as u32;
    let mut out = vec![0u8; PIXEL_OFFSET + pixels.len()];
    write_frame_prefix(&mut out, &h, sent_ns);
    out[PIXEL_OFFSET..].copy_from_slice(pixels);
    out
}
