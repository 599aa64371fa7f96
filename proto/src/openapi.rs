//! OpenAPI schemas (utoipa) for the REST-facing types that are not derived in
//! place: [`crate::FishId`] (a validated integer) and shoal-twin's turn direction
//! (shoal-twin stays free of any web dependency). Only with the `openapi` feature.

use std::borrow::Cow;

use utoipa::openapi::schema::{ObjectBuilder, SchemaType, Type};
use utoipa::openapi::{RefOr, Schema};

impl utoipa::PartialSchema for crate::FishId {
    fn schema() -> RefOr<Schema> {
        ObjectBuilder::new()
            .schema_type(SchemaType::Type(Type::Integer))
            .minimum(Some(f64::from(crate::FishId::MIN)))
            .maximum(Some(f64::from(crate::FishId::MAX)))
            .description(Some("Fish id, 1..=250 (the radio address)"))
            .into()
    }
}

impl utoipa::ToSchema for crate::FishId {
    fn name() -> Cow<'static, str> {
        Cow::Borrowed("FishId")
    }
}

/// Which way to turn, seen from above with the fish's head forward
/// (schema of `shoal_proto::TurnDirection`).
#[derive(utoipa::ToSchema)]
#[schema(rename_all = "snake_case")]
pub enum TurnDirection {
    Left,
    Right,
}
