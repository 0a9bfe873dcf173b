FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md constraints.txt ./
COPY solver ./solver
COPY backend ./backend
COPY storage ./storage
COPY frontend ./frontend
RUN pip install --no-cache-dir -c constraints.txt .[postgres,gateway] \
    && useradd --create-home --uid 1000 ccmpc \
    && mkdir -p /data /results /var/lib/ccmpc-gateway && chown ccmpc /data /results /var/lib/ccmpc-gateway
USER ccmpc
ENV CCMPC_DATABASE=/data/ccmpc.db CCMPC_WORKDIR=/data/work
EXPOSE 8000
ENTRYPOINT ["ccmpc"]
CMD ["serve", "--host", "0.0.0.0", "--port", "8000"]
