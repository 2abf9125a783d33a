//! The Earth's magnetic field at a site and date, from the World Magnetic Model
//! (crate `world_magnetic_model`, which carries WMM2020 and WMM2025 and picks by date).

use time::Date;
use uom::si::angle::degree;
use uom::si::f32::{Angle, Length};
use uom::si::length::meter;
use uom::si::magnetic_flux_density::nanotesla;

/// The main field's elements (north X, east Y, down Z, horizontal H, total F; inclination
/// I positive down; declination D positive east).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EarthField {
    pub x_nt: f64,
    pub y_nt: f64,
    pub z_nt: f64,
    pub h_nt: f64,
    pub f_nt: f64,
    pub inclination_deg: f64,
    pub declination_deg: f64,
}

/// Why the model cannot be evaluated.
#[derive(Debug, thiserror::Error)]
pub enum FieldError {
    #[error("date `{0}` is not a date of the form YYYY-MM-DD")]
    BadDate(String),
    #[error("the World Magnetic Model cannot be evaluated there: {0}")]
    Model(world_magnetic_model::Error),
}

/// Parses `YYYY-MM-DD`.
pub fn parse_date(text: &str) -> Result<Date, FieldError> {
    let format = time::macros::format_description!("[year]-[month]-[day]");
    Date::parse(text.trim(), &format).map_err(|_| FieldError::BadDate(text.to_string()))
}

/// Evaluates WMM at latitude and longitude (degrees, WGS 84), height above the ellipsoid
/// (metres) and date.
pub fn earth_field(
    latitude_deg: f64,
    longitude_deg: f64,
    height_m: f64,
    date: Date,
) -> Result<EarthField, FieldError> {
    let field = world_magnetic_model::GeomagneticField::new(
        Length::new::<meter>(height_m as f32),
        Angle::new::<degree>(latitude_deg as f32),
        Angle::new::<degree>(longitude_deg as f32),
        date,
    )
    .map_err(FieldError::Model)?;
    let nt = |b: uom::si::f32::MagneticFluxDensity| b.get::<nanotesla>() as f64;
    Ok(EarthField {
        x_nt: nt(field.x()),
        y_nt: nt(field.y()),
        z_nt: nt(field.z()),
        h_nt: nt(field.h()),
        f_nt: nt(field.f()),
        inclination_deg: field.inclination().get::<degree>() as f64,
        declination_deg: field.declination().get::<degree>() as f64,
    })
}
