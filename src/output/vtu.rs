//! VTK XML unstructured grids (.vtu, raw appended binary, UInt64 headers) of hexahedra, and the
//! ParaView collection (.pvd) that makes a time series of them.

use glam::DVec3;
use std::fmt::Write as _;

/// One named array of point or cell data.
pub enum DataArray<'a> {
    F64 {
        name: &'a str,
        components: usize,
        values: &'a [f64],
    },
    U8 {
        name: &'a str,
        values: &'a [u8],
    },
}

impl DataArray<'_> {
    fn header(&self, offset: usize) -> String {
        let (ty, name, comps) = match self {
            DataArray::F64 {
                name, components, ..
            } => ("Float64", *name, *components),
            DataArray::U8 { name, .. } => ("UInt8", *name, 1),
        };
        format!(
            r#"<DataArray type="{ty}" Name="{name}" NumberOfComponents="{comps}" format="appended" offset="{offset}"/>"#
        )
    }

    fn bytes(&self) -> Vec<u8> {
        match self {
            DataArray::F64 { values, .. } => values.iter().flat_map(|v| v.to_le_bytes()).collect(),
            DataArray::U8 { values, .. } => values.to_vec(),
        }
    }
}

const VTK_HEXAHEDRON: u8 = 12;

/// The .vtu file of a hexahedral mesh with the given point and cell data.
pub fn unstructured_grid(
    points: &[DVec3],
    cells: &[[u32; 8]],
    point_data: &[DataArray],
    cell_data: &[DataArray],
) -> Vec<u8> {
    let coords: Vec<f64> = points.iter().flat_map(|p| p.to_array()).collect();
    let connectivity: Vec<u8> = cells
        .iter()
        .flatten()
        .flat_map(|&n| (n as i64).to_le_bytes())
        .collect();
    let offsets: Vec<u8> = (1..=cells.len())
        .flat_map(|c| (8 * c as i64).to_le_bytes())
        .collect();
    let types = vec![VTK_HEXAHEDRON; cells.len()];

    let mut blocks: Vec<Vec<u8>> = Vec::new();
    let mut offset = 0usize;
    let mut push = |bytes: Vec<u8>, blocks: &mut Vec<Vec<u8>>| -> usize {
        let at = offset;
        offset += 8 + bytes.len();
        blocks.push(bytes);
        at
    };
    let mut xml = String::new();
    xml.push_str("<?xml version=\"1.0\"?>\n");
    xml.push_str(r#"<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" header_type="UInt64">"#);
    let _ = write!(
        xml,
        "\n<UnstructuredGrid>\n<Piece NumberOfPoints=\"{}\" NumberOfCells=\"{}\">\n<PointData>\n",
        points.len(),
        cells.len()
    );
    for a in point_data {
        let at = push(a.bytes(), &mut blocks);
        let _ = writeln!(xml, "{}", a.header(at));
    }
    xml.push_str("</PointData>\n<CellData>\n");
    for a in cell_data {
        let at = push(a.bytes(), &mut blocks);
        let _ = writeln!(xml, "{}", a.header(at));
    }
    xml.push_str("</CellData>\n<Points>\n");
    let at = push(
        coords.iter().flat_map(|v| v.to_le_bytes()).collect(),
        &mut blocks,
    );
    let _ = writeln!(
        xml,
        r#"<DataArray type="Float64" Name="Points" NumberOfComponents="3" format="appended" offset="{at}"/>"#
    );
    xml.push_str("</Points>\n<Cells>\n");
    let at = push(connectivity, &mut blocks);
    let _ = writeln!(
        xml,
        r#"<DataArray type="Int64" Name="connectivity" format="appended" offset="{at}"/>"#
    );
    let at = push(offsets, &mut blocks);
    let _ = writeln!(
        xml,
        r#"<DataArray type="Int64" Name="offsets" format="appended" offset="{at}"/>"#
    );
    let at = push(types, &mut blocks);
    let _ = writeln!(
        xml,
        r#"<DataArray type="UInt8" Name="types" format="appended" offset="{at}"/>"#
    );
    xml.push_str("</Cells>\n</Piece>\n</UnstructuredGrid>\n<AppendedData encoding=\"raw\">\n_");
    let mut out = xml.into_bytes();
    for b in blocks {
        out.extend_from_slice(&(b.len() as u64).to_le_bytes());
        out.extend_from_slice(&b);
    }
    out.extend_from_slice(b"\n</AppendedData>\n</VTKFile>\n");
    out
}

/// A .pvd collection listing (time, file) pairs, files relative to the .pvd.
pub fn collection(entries: &[(f64, String)]) -> String {
    let mut s = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"1.0\" byte_order=\"LittleEndian\">\n<Collection>\n",
    );
    for (t, file) in entries {
        let _ = writeln!(s, r#"<DataSet timestep="{t:e}" part="0" file="{file}"/>"#);
    }
    s.push_str("</Collection>\n</VTKFile>\n");
    s
}

/// A Float64 array of a .vtu file that [`unstructured_grid`] wrote (raw appended data, UInt64
/// block headers), by name; None where the file has no such array.
pub fn read_f64_array(bytes: &[u8], name: &str) -> Result<Option<Vec<f64>>, String> {
    let marker = b"<AppendedData encoding=\"raw\">\n_";
    let start = bytes
        .windows(marker.len())
        .position(|w| w == marker)
        .ok_or("no raw appended data: not a .vtu file sulcus wrote")?
        + marker.len();
    let xml = String::from_utf8_lossy(&bytes[..start]);
    let Some(header) = xml
        .lines()
        .find(|l| l.contains(&format!("Name=\"{name}\"")) && l.contains("<DataArray"))
    else {
        return Ok(None);
    };
    if !header.contains("type=\"Float64\"") {
        return Err(format!("the array `{name}` is not Float64"));
    }
    let offset: usize = header
        .split("offset=\"")
        .nth(1)
        .and_then(|s| s.split('"').next())
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| format!("the array `{name}` has no offset"))?;
    let at = start + offset;
    let size = bytes
        .get(at..at + 8)
        .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")) as usize)
        .ok_or_else(|| format!("the array `{name}` lies beyond the end of the file"))?;
    let data = bytes
        .get(at + 8..at + 8 + size)
        .ok_or_else(|| format!("the array `{name}` is cut short"))?;
    Ok(Some(
        data.chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
            .collect(),
    ))
}

/// The (time, file) pairs of a .pvd collection that [`collection`] wrote.
pub fn read_collection(text: &str) -> Vec<(f64, String)> {
    let attribute = |line: &str, key: &str| {
        line.split(&format!("{key}=\""))
            .nth(1)
            .and_then(|s| s.split('"').next())
            .map(str::to_string)
    };
    text.lines()
        .filter(|l| l.contains("<DataSet"))
        .filter_map(|l| {
            let t = attribute(l, "timestep")?.parse().ok()?;
            Some((t, attribute(l, "file")?))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arrays_written_are_read_back_bit_for_bit() {
        let points = [DVec3::ZERO, DVec3::X, DVec3::Y];
        let u = [0.1, -2.5e-300, 3.0, 1.0, 2.0, f64::MAX, 7.0, 8.0, 9.0];
        let c = [0.5, 1.5, 2.5];
        let bytes = unstructured_grid(
            &points,
            &[],
            &[
                DataArray::F64 {
                    name: "u",
                    components: 3,
                    values: &u,
                },
                DataArray::F64 {
                    name: "c",
                    components: 1,
                    values: &c,
                },
            ],
            &[],
        );
        assert_eq!(read_f64_array(&bytes, "u").unwrap().unwrap(), u);
        assert_eq!(read_f64_array(&bytes, "c").unwrap().unwrap(), c);
        assert_eq!(read_f64_array(&bytes, "f").unwrap(), None);
        assert!(read_f64_array(b"not a vtu", "u").is_err());
        let pvd = collection(&[(0.0, "fields/a.vtu".into()), (2.5, "fields/b.vtu".into())]);
        assert_eq!(
            read_collection(&pvd),
            [
                (0.0, "fields/a.vtu".to_string()),
                (2.5, "fields/b.vtu".into())
            ]
        );
    }
}
