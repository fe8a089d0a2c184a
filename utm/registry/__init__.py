"""Vehicle registry: SQLAlchemy models, Alembic migrations, repositories."""
