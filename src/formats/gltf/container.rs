//! Container and buffers: the .glb header and chunks, buffers, accessor checks.

use super::*;

pub(super) const GLB_MAGIC: &[u8; 4] = b"glTF";
pub(super) const GLB_CHUNK_JSON: u32 = 0x4E4F_534A;

/// Parses the document and loads its buffers (GLB binary chunk, data URIs, files beside it).
pub(super) fn load_document(path: &Path, bytes: &[u8]) -> Result<(gltf::Document, Vec<Vec<u8>>)> {
    let is_glb = bytes.starts_with(GLB_MAGIC);
    let ext = crate::formats::extension(path);
    if is_glb {
        check_glb_container(path, bytes)?;
    } else if ext == "glb" {
        return Err(Error::format(path, Some(0), "not a binary glTF: the file does not start with the magic \"glTF\""));
    } else if bytes.iter().find(|b| !b.is_ascii_whitespace()) != Some(&b'{') {
        return Err(Error::format(path, Some(0), "not a glTF: the file is neither a JSON object nor a binary glTF"));
    }
    let invalid = |e: gltf::Error| Error::format(path, None, format!("not a valid glTF 2.0 file: {e}"));
    // Indices first: the crate's validation follows some of them unchecked.
    let gltf::Gltf { document, mut blob } = gltf::Gltf::from_slice_without_validation(bytes).map_err(invalid)?;
    check_indices(path, document.as_json())?;
    let document = gltf::Document::from_json(document.into_json()).map_err(invalid)?;

    let mut buffers = Vec::new();
    for buffer in document.buffers() {
        let i = buffer.index();
        let data = match buffer.source() {
            gltf::buffer::Source::Bin => blob
                .take()
                .ok_or_else(|| Error::format(path, None, format!("buffer {i} refers to the binary chunk, which the file does not have")))?,
            gltf::buffer::Source::Uri(uri) if uri.starts_with("data:") => {
                data_uri_bytes(uri).map_err(|e| Error::format(path, None, format!("buffer {i}: its data URI does not decode: {e}")))?
            }
            gltf::buffer::Source::Uri(uri) => {
                let file = file_inside(path, uri).map_err(|why| Error::format(path, None, format!("buffer {i}: {why}")))?;
                std::fs::read(&file).map_err(|e| {
                    Error::format(path, None, format!("buffer {i}: cannot read its file '{uri}' ({}): {e}", file.display()))
                })?
            }
        };
        if data.len() < buffer.length() {
            return Err(Error::format(
                path,
                None,
                format!("buffer {i} has {} bytes but the document declares {}", data.len(), buffer.length()),
            ));
        }
        buffers.push(data);
    }
    Ok((document, buffers))
}

/// The bytes of a data URI, `data:[<mime type>];base64,<data>`: glTF embeds buffers and images
/// base64-encoded only.
pub(super) fn data_uri_bytes(uri: &str) -> std::result::Result<Vec<u8>, String> {
    let rest = uri.strip_prefix("data:").ok_or("not a data URI")?;
    let (header, data) = rest.split_once(',').ok_or("no ',' before its data")?;
    if !header.ends_with(";base64") {
        return Err(format!("'{header}' is not base64-encoded"));
    }
    base64::decode(data.trim()).map_err(|e| e.to_string())
}

/// Checks the GLB header and chunk table against the file size, naming the offset of what is cut.
pub(super) fn check_glb_container(path: &Path, bytes: &[u8]) -> Result<()> {
    let len = bytes.len();
    let u32_at = |o: usize| u32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
    if len < 12 {
        return Err(Error::format(path, Some(len as u64), "truncated binary glTF: the file ends inside the 12-byte header"));
    }
    let version = u32_at(4);
    if version != 2 {
        return Err(Error::format(path, Some(4), format!("binary glTF version {version}; only version 2 is supported")));
    }
    let declared = u32_at(8) as usize;
    if declared > len {
        return Err(Error::format(
            path,
            Some(len as u64),
            format!("truncated binary glTF: the header declares {declared} bytes but the file ends after {len}"),
        ));
    }
    let mut offset = 12usize;
    let mut chunk = 0;
    while offset < declared {
        if offset + 8 > declared {
            return Err(Error::format(path, Some(offset as u64), "truncated binary glTF: the file ends inside a chunk header"));
        }
        let chunk_len = u32_at(offset) as usize;
        let chunk_type = u32_at(offset + 4);
        if chunk == 0 && chunk_type != GLB_CHUNK_JSON {
            return Err(Error::format(path, Some(offset as u64 + 4), "binary glTF: the first chunk is not JSON"));
        }
        if offset + 8 + chunk_len > declared {
            return Err(Error::format(
                path,
                Some(offset as u64),
                format!("truncated binary glTF: chunk {chunk} declares {chunk_len} bytes but the file ends after {}", declared - offset - 8),
            ));
        }
        offset += 8 + chunk_len;
        chunk += 1;
    }
    if chunk == 0 {
        return Err(Error::format(path, Some(12), "binary glTF without a JSON chunk"));
    }
    Ok(())
}

/// URI percent-decoding of a relative buffer path ("my%20mesh.bin").
/// The file a URI of the glTF at `path` names, when it is a relative path inside the glTF's folder;
/// otherwise why not. An absolute path, a `file:` URL or one that climbs out with `..` would make
/// any readable file on the machine into vertex or image data.
pub(super) fn file_inside(path: &Path, uri: &str) -> std::result::Result<PathBuf, String> {
    let decoded = percent_decode(uri);
    let relative = Path::new(&decoded);
    let outside = uri.contains(':') || relative.is_absolute() || relative.components().any(|c| !matches!(c, std::path::Component::Normal(_) | std::path::Component::CurDir));
    if outside {
        return Err(format!("'{uri}' is not a file inside the glTF's folder (only relative files there and data URIs are read)"));
    }
    Ok(path.parent().unwrap_or(Path::new(".")).join(relative))
}

pub(super) fn percent_decode(s: &str) -> String {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' && i + 2 < bytes.len() {
            if let Some(v) = s.get(i + 1..i + 3).and_then(|h| u8::from_str_radix(h, 16).ok()) {
                out.push(v);
                i += 3;
                continue;
            }
        }
        out.push(bytes[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Checks that every accessor lies inside its buffer view and every view inside its buffer, so
/// that reading them later cannot run off the data (the `gltf` crate assumes it).
pub(super) fn check_accessors(path: &Path, document: &gltf::Document, buffers: &[Vec<u8>]) -> Result<()> {
    let view_range = |view: &gltf::buffer::View, offset: usize, count: usize, elem: usize, what: &str| -> Result<()> {
        let fail = |msg: String| Err(Error::format(path, None, format!("{what}: {msg}")));
        let buffer_len = buffers.get(view.buffer().index()).map_or(0, |b| b.len());
        match view.offset().checked_add(view.length()) {
            Some(end) if end <= buffer_len => {}
            _ => return fail(format!("buffer view {} runs past the end of buffer {}", view.index(), view.buffer().index())),
        }
        let stride = view.stride().unwrap_or(elem);
        if stride < elem {
            return fail(format!("buffer view {} has stride {stride}, smaller than an element ({elem} bytes)", view.index()));
        }
        if count == 0 {
            return fail("count is 0".into());
        }
        let end = stride.checked_mul(count - 1).and_then(|x| x.checked_add(elem)).and_then(|x| x.checked_add(offset));
        match end {
            Some(end) if end <= view.length() => Ok(()),
            _ => fail(format!("{count} elements of {elem} bytes run past the end of buffer view {}", view.index())),
        }
    };
    for accessor in document.accessors() {
        let what = format!("accessor {}", accessor.index());
        if accessor.count() == 0 {
            return Err(Error::format(path, None, format!("{what}: count is 0")));
        }
        if let Some(view) = accessor.view() {
            view_range(&view, accessor.offset(), accessor.count(), accessor.size(), &what)?;
        }
        if let Some(sparse) = accessor.sparse() {
            let indices = sparse.indices();
            view_range(&indices.view(), indices.offset(), sparse.count(), indices.index_type().size(), &format!("{what} sparse indices"))?;
            let values = sparse.values();
            view_range(&values.view(), values.offset(), sparse.count(), accessor.size(), &format!("{what} sparse values"))?;
        }
    }
    Ok(())
}

/// Refuses an accessor of the wrong shape for its role before the `gltf` crate reads it.
pub(super) fn expect_accessor(
    path: &Path,
    accessor: &gltf::Accessor,
    dimensions: Dimensions,
    types: &[DataType],
    role: &str,
) -> Result<()> {
    if accessor.dimensions() != dimensions || !types.contains(&accessor.data_type()) {
        return Err(Error::format(
            path,
            None,
            format!(
                "accessor {} ({role}) is {:?} of {:?}; expected {dimensions:?} of one of {types:?}",
                accessor.index(),
                accessor.dimensions(),
                accessor.data_type()
            ),
        ));
    }
    if accessor.view().is_none() && accessor.sparse().is_none() {
        return Err(Error::format(path, None, format!("accessor {} ({role}) has no data", accessor.index())));
    }
    Ok(())
}

pub(super) fn missing(path: &Path, what: String) -> Error {
    Error::format(path, None, format!("{what}: the data cannot be read"))
}

#[cfg(test)]
mod data_uri_tests {
    use super::data_uri_bytes;

    #[test]
    fn a_base64_data_uri_decodes_and_anything_else_is_named() {
        assert_eq!(data_uri_bytes("data:application/octet-stream;base64,AAEC/w==").unwrap(), vec![0, 1, 2, 255]);
        assert_eq!(data_uri_bytes("data:;base64,").unwrap(), Vec::<u8>::new());
        assert!(data_uri_bytes("data:text/plain,hello").unwrap_err().contains("not base64"));
        assert!(data_uri_bytes("data:application/octet-stream;base64").unwrap_err().contains("','"));
        assert!(data_uri_bytes("data:application/octet-stream;base64,@@@").is_err());
    }
}
