//! `inclino field`: the Earth field from WMM, one `name value` pair a line.

use inclino::wmm::{self, FieldError};

/// The printed lines for a position and date.
pub fn field_report(
    latitude_deg: f64,
    longitude_deg: f64,
    height_m: f64,
    date: &str,
) -> Result<String, FieldError> {
    let date = wmm::parse_date(date)?;
    let f = wmm::earth_field(latitude_deg, longitude_deg, height_m, date)?;
    Ok(format!(
        "X_nT {}\nY_nT {}\nZ_nT {}\nH_nT {}\nF_nT {}\nI_deg {}\nD_deg {}\n",
        f.x_nt, f.y_nt, f.z_nt, f.h_nt, f.f_nt, f.inclination_deg, f.declination_deg
    ))
}
