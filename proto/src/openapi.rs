//! The OpenAPI schema (utoipa) of the one REST-facing type that is not derived
//! in place: [`crate::FishId`] (a validated integer). Only with the `openapi`
//! feature.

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
