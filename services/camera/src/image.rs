//! An 8-bit image in memory (gray or BGR, packed rows) and its conversion to and from
//! OpenCV `Mat`s. The one image type the sources yield, the EuRoC writer takes and the
//! binary copies into a loaned shared-memory frame.

use opencv::core::{Mat, MatTraitConst, MatTraitConstManual};
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

/// Pixel layout of an [`Image`] (the bus's `Gray8` / `Bgr8`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PixelFormat {
    /// 8-bit gray, 1 byte per pixel.
    #[default]
    Gray8,
    /// 8-bit BGR (OpenCV's order), 3 bytes per pixel.
    Bgr8,
}

impl PixelFormat {
    pub fn bytes_per_pixel(self) -> usize {
        match self {
            PixelFormat::Gray8 => 1,
            PixelFormat::Bgr8 => 3,
        }
    }

    /// The bus's pixel format.
    pub fn to_schema(self) -> vnav_schemas::PixelFormat {
        match self {
            PixelFormat::Gray8 => vnav_schemas::PixelFormat::Gray8,
            PixelFormat::Bgr8 => vnav_schemas::PixelFormat::Bgr8,
        }
    }

    /// OpenCV imread/imdecode flag for this format.
    pub fn imread_flag(self) -> i32 {
        match self {
            PixelFormat::Gray8 => opencv::imgcodecs::IMREAD_GRAYSCALE,
            PixelFormat::Bgr8 => opencv::imgcodecs::IMREAD_COLOR,
        }
    }
}

/// Packed 8-bit image: `data.len() == width * height * format.bytes_per_pixel()`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub format: PixelFormat,
    pub data: Vec<u8>,
}

impl Image {
    pub fn new(width: u32, height: u32, format: PixelFormat, data: Vec<u8>) -> Result<Image, String> {
        let need = width as usize * height as usize * format.bytes_per_pixel();
        if data.len() != need {
            return Err(format!("{width}x{height} {format:?} needs {need} bytes, got {}", data.len()));
        }
        Ok(Image { width, height, format, data })
    }

    /// Bytes of one packed row.
    pub fn row_bytes(&self) -> usize {
        self.width as usize * self.format.bytes_per_pixel()
    }

    /// Image from rows `stride` bytes apart (a frame in shared memory, a renderer buffer).
    pub fn from_strided(width: u32, height: u32, format: PixelFormat, stride: usize, src: &[u8]) -> Result<Image, String> {
        let row = width as usize * format.bytes_per_pixel();
        if stride < row || (height > 0 && src.len() < stride * (height as usize - 1) + row) {
            return Err(format!("buffer of {} bytes with stride {stride} does not hold {width}x{height} {format:?}", src.len()));
        }
        let mut data = Vec::with_capacity(row * height as usize);
        for r in 0..height as usize {
            data.extend_from_slice(&src[r * stride..r * stride + row]);
        }
        Ok(Image { width, height, format, data })
    }

    /// Copies the pixels into `out` with rows `stride` bytes apart.
    pub fn copy_to_strided(&self, out: &mut [u8], stride: usize) {
        let row = self.row_bytes();
        for (r, src) in self.data.chunks_exact(row.max(1)).enumerate() {
            out[r * stride..r * stride + row].copy_from_slice(src);
        }
    }

    /// From an 8-bit OpenCV Mat with 1, 3 or 4 channels, converted to `format`
    /// (colour to gray by OpenCV's BT.601 luma, gray to BGR by replication).
    pub fn from_mat(mat: &Mat, format: PixelFormat) -> Result<Image, String> {
        use opencv::imgproc::{COLOR_BGR2GRAY, COLOR_BGRA2BGR, COLOR_BGRA2GRAY, COLOR_GRAY2BGR, cvt_color_def};
        if mat.empty() {
            return Err("empty image".into());
        }
        if mat.depth() != opencv::core::CV_8U {
            return Err(format!("image depth {} is not 8-bit", mat.depth()));
        }
        let code = match (mat.channels(), format) {
            (1, PixelFormat::Gray8) | (3, PixelFormat::Bgr8) => None,
            (3, PixelFormat::Gray8) => Some(COLOR_BGR2GRAY),
            (4, PixelFormat::Gray8) => Some(COLOR_BGRA2GRAY),
            (4, PixelFormat::Bgr8) => Some(COLOR_BGRA2BGR),
            (1, PixelFormat::Bgr8) => Some(COLOR_GRAY2BGR),
            (c, _) => return Err(format!("{c}-channel images are not supported")),
        };
        let converted;
        let m = match code {
            Some(code) => {
                let mut out = Mat::default();
                cvt_color_def(mat, &mut out, code).map_err(|e| e.to_string())?;
                converted = out;
                &converted
            }
            None => mat,
        };
        let (w, h) = (m.cols() as u32, m.rows() as u32);
        let data = if m.is_continuous() {
            m.data_bytes().map_err(|e| e.to_string())?.to_vec()
        } else {
            let mut v = Vec::with_capacity(w as usize * h as usize * format.bytes_per_pixel());
            for r in 0..m.rows() {
                let row = m.row(r).map_err(|e| e.to_string())?;
                let row = row.try_clone().map_err(|e| e.to_string())?;
                v.extend_from_slice(row.data_bytes().map_err(|e| e.to_string())?);
            }
            v
        };
        Image::new(w, h, format, data)
    }

    /// A Mat holding a copy of the pixels.
    pub fn to_mat(&self) -> Result<Mat, String> {
        let typ = match self.format {
            PixelFormat::Gray8 => opencv::core::CV_8UC1,
            PixelFormat::Bgr8 => opencv::core::CV_8UC3,
        };
        let mut m = Mat::new_rows_cols_with_default(self.height as i32, self.width as i32, typ, opencv::core::Scalar::all(0.0))
            .map_err(|e| e.to_string())?;
        m.data_bytes_mut().map_err(|e| e.to_string())?.copy_from_slice(&self.data);
        Ok(m)
    }

    /// PNG bytes (lossless: what the EuRoC layout stores).
    pub fn encode_png(&self) -> Result<Vec<u8>, String> {
        let m = self.to_mat()?;
        let mut buf = opencv::core::Vector::<u8>::new();
        let ok = opencv::imgcodecs::imencode_def(".png", &m, &mut buf).map_err(|e| e.to_string())?;
        if !ok {
            return Err("PNG encoder refused the image".into());
        }
        Ok(buf.to_vec())
    }

    /// Decodes PNG/JPEG/... bytes to `format`.
    pub fn decode(bytes: &[u8], format: PixelFormat) -> Result<Image, String> {
        if bytes.is_empty() {
            return Err("empty file".into());
        }
        let buf = opencv::core::Vector::<u8>::from_slice(bytes);
        let m = opencv::imgcodecs::imdecode(&buf, opencv::imgcodecs::IMREAD_UNCHANGED).map_err(|e| e.to_string())?;
        if m.empty() {
            return Err("not a decodable image (corrupt or unknown format)".into());
        }
        let m = if m.depth() != opencv::core::CV_8U {
            // 16-bit PNGs (some datasets) scaled to 8 bits.
            let mut out = Mat::default();
            m.convert_to(&mut out, opencv::core::CV_8U, 1.0 / 256.0, 0.0).map_err(|e| e.to_string())?;
            out
        } else {
            m
        };
        Image::from_mat(&m, format)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trip_and_strides() {
        let data: Vec<u8> = (0..6 * 4 * 3).map(|i| (i * 7 % 256) as u8).collect();
        let img = Image::new(6, 4, PixelFormat::Bgr8, data).unwrap();
        let png = img.encode_png().unwrap();
        assert_eq!(&png[1..4], b"PNG");
        assert_eq!(Image::decode(&png, PixelFormat::Bgr8).unwrap(), img);
        // BGR → gray uses OpenCV's luma 0.299 R + 0.587 G + 0.114 B (pixel 0: B=0, G=7, R=14).
        let g = Image::decode(&png, PixelFormat::Gray8).unwrap();
        assert_eq!(g.data[0], (0.299f64 * 14.0 + 0.587 * 7.0).round() as u8);
        let mut buf = vec![0u8; 20 * 4];
        img.copy_to_strided(&mut buf, 20);
        assert_eq!(Image::from_strided(6, 4, PixelFormat::Bgr8, 20, &buf).unwrap(), img);
        assert!(Image::from_strided(6, 4, PixelFormat::Bgr8, 17, &buf).is_err());
        assert!(Image::decode(b"not an image", PixelFormat::Gray8).is_err());
        assert!(Image::new(2, 2, PixelFormat::Gray8, vec![0; 3]).is_err());
    }
}
