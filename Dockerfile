FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY solver ./solver
COPY backend ./backend
COPY storage ./storage
RUN pip install --no-cache-dir .
ENTRYPOINT ["ccmpc"]
CMD ["sweep", "--family", "paper", "--event", "oct2005", "--workers", "2", "--out", "/results"]
