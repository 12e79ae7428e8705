//! Frames for the link: downscale and JPEG on the sending side, back to raw
//! pixels on the receiving side, so local subscribers only ever see raw
//! frames. A colour JPEG comes back as BGR (OpenCV's order, which our
//! cameras publish), a grey one as Gray8.

use anyhow::{Context, Result, bail};
use image::codecs::jpeg::JpegEncoder;
use image::{ExtendedColorType, ImageFormat};
use vnav_schemas::frame::{FrameHeader, PixelFormat, encode_frame};

/// Box-filter downscale by an integer factor (each output pixel is the mean
/// of a factor×factor block), tightly packed.
pub fn downscale(h: &FrameHeader, pixels: &[u8], factor: u32) -> (FrameHeader, Vec<u8>) {
    let bpp = h.format.bytes_per_pixel();
    let (w, hh) = ((h.width / factor).max(1), (h.height / factor).max(1));
    let mut out = vec![0u8; (w * hh) as usize * bpp];
    let n = factor * factor;
    for y in 0..hh {
        for x in 0..w {
            for c in 0..bpp {
                let mut sum = 0u32;
                for dy in 0..factor {
                    let row = ((y * factor + dy) * h.stride) as usize;
                    for dx in 0..factor {
                        sum += pixels[row + ((x * factor + dx) as usize) * bpp + c] as u32;
                    }
                }
                out[(y * w + x) as usize * bpp + c] = ((sum + n / 2) / n) as u8;
            }
        }
    }
    let mut nh = FrameHeader::raw(h.seq, h.stamp_ns, h.camera, h.format, w, hh);
    nh.exposure_us = h.exposure_us;
    (nh, out)
}

/// JPEG-encodes a raw frame into a whole frame message (envelope included).
pub fn to_jpeg_message(h: &FrameHeader, pixels: &[u8], quality: u8, sent_ns: u64) -> Result<Vec<u8>> {
    let (w, hh) = (h.width as usize, h.height as usize);
    let bpp = h.format.bytes_per_pixel();
    // Pack rows (drop stride padding) and reorder BGR to RGB for the encoder.
    let mut packed = Vec::with_capacity(w * hh * bpp);
    for y in 0..hh {
        let row = &pixels[y * h.stride as usize..y * h.stride as usize + w * bpp];
        match h.format {
            PixelFormat::Bgr8 => row.chunks_exact(3).for_each(|p| packed.extend_from_slice(&[p[2], p[1], p[0]])),
            _ => packed.extend_from_slice(row),
        }
    }
    let color = match h.format {
        PixelFormat::Gray8 => ExtendedColorType::L8,
        PixelFormat::Bgr8 | PixelFormat::Rgb8 => ExtendedColorType::Rgb8,
        PixelFormat::Jpeg => bail!("frame is already JPEG"),
    };
    let mut jpeg = Vec::new();
    JpegEncoder::new_with_quality(&mut jpeg, quality)
        .encode(&packed, h.width, h.height, color)
        .context("JPEG encoding")?;
    let mut jh = *h;
    jh.format = PixelFormat::Jpeg;
    jh.stride = 0;
    jh.data_len = jpeg.len() as u32;
    Ok(encode_frame(&jh, &jpeg, sent_ns))
}

/// Decodes a JPEG frame back into raw pixels (Gray8 or Bgr8).
pub fn from_jpeg(h: &FrameHeader, jpeg: &[u8]) -> Result<(FrameHeader, Vec<u8>)> {
    let img = image::load_from_memory_with_format(jpeg, ImageFormat::Jpeg).context("JPEG frame does not decode")?;
    let (format, pixels) = match img.color().channel_count() {
        1 => (PixelFormat::Gray8, img.into_luma8().into_raw()),
        _ => {
            let mut rgb = img.into_rgb8().into_raw();
            rgb.chunks_exact_mut(3).for_each(|p| p.swap(0, 2));
            (PixelFormat::Bgr8, rgb)
        }
    };
    let mut rh = FrameHeader::raw(h.seq, h.stamp_ns, h.camera, format, h.width, h.height);
    rh.exposure_us = h.exposure_us;
    if rh.data_len as usize != pixels.len() {
        bail!("JPEG is not {}x{} as its header says", h.width, h.height);
    }
    Ok((rh, pixels))
}

#[cfg(test)]
mod tests {
    use super::*;
    use vnav_schemas::frame::decode_frame;
    use vnav_schemas::CameraId;

    #[test]
    fn downscale_averages_blocks() {
        let h = FrameHeader::raw(1, 2, CameraId::Down, PixelFormat::Gray8, 4, 2);
        let px = [0, 2, 10, 20, 4, 6, 30, 40];
        let (nh, out) = downscale(&h, &px, 2);
        assert_eq!((nh.width, nh.height, nh.stride), (2, 1, 2));
        assert_eq!(out, vec![3, 25]);
    }

    #[test]
    fn jpeg_round_trip_keeps_size_format_and_content() {
        let (w, hh) = (64u32, 48u32);
        let h = FrameHeader::raw(5, 77, CameraId::Front, PixelFormat::Bgr8, w, hh);
        let mut px = vec![0u8; (w * hh * 3) as usize];
        for y in 0..hh as usize {
            for x in 0..w as usize {
                let i = (y * w as usize + x) * 3;
                px[i] = (x * 4) as u8; // blue ramp
                px[i + 2] = (y * 5) as u8; // red ramp
            }
        }
        let msg = to_jpeg_message(&h, &px, 90, 0).unwrap();
        let (_, jh, jpeg) = decode_frame(&msg).unwrap();
        assert_eq!(jh.format, PixelFormat::Jpeg);
        assert!(jpeg.len() < px.len());
        let (rh, back) = from_jpeg(&jh, jpeg).unwrap();
        assert_eq!((rh.width, rh.height, rh.format, rh.seq, rh.stamp_ns), (w, hh, PixelFormat::Bgr8, 5, 77));
        let err: f64 = px.iter().zip(&back).map(|(a, b)| (*a as f64 - *b as f64).abs()).sum::<f64>() / px.len() as f64;
        assert!(err < 4.0, "mean abs error {err}");
        // channel order survived: blue grows with x at the right edge
        let i = (10 * w as usize + 60) * 3;
        assert!(back[i] > 200 && back[i + 2] < 80, "{:?}", &back[i..i + 3]);
    }

    #[test]
    fn corrupt_jpeg_is_an_error() {
        let h = FrameHeader { format: PixelFormat::Jpeg, ..FrameHeader::raw(0, 0, CameraId::Down, PixelFormat::Gray8, 8, 8) };
        assert!(from_jpeg(&h, b"\xff\xd8garbage").is_err());
    }
}
